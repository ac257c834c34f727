"""``python -m formation_drake.fuzzy``: formation_drake/cli/fuzzy.py."""
