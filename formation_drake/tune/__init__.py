"""``python -m formation_drake.tune``: formation_drake/cli/tune.py."""
