"""``python -m formation_drake.compare``: formation_drake/cli/compare.py."""
