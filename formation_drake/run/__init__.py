"""``python -m formation_drake.run``: formation_drake/cli/run.py."""
