"""The verbs (one module each) and the options they share.

`python -m formation_drake.<verb>` runs `formation_drake/<verb>/__main__.py`, which
calls the verb's `main` here; `formation-drake <verb>` (the console script) is
`formation_drake.cli.main`.
"""
