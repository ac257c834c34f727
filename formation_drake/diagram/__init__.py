"""``python -m formation_drake.diagram``: formation_drake/cli/diagram.py."""
