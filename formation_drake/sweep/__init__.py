"""``python -m formation_drake.sweep``: formation_drake/cli/sweep.py."""
