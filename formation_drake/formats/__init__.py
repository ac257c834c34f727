"""The formats formation_drake reads and writes: YAML numbers (the one YAML loader),
text tables (the one cell escaping) and a run's log file (log.npz).
"""
