"""The built-in switching-gain schedulers (Fig. 6): fuzzy and constant.

Registered in `formation_drake.registry.BUILTINS` as "module:factory" strings, imported
when first named; a speed-loops block names its scheduler in `Block.gain_scheduler`.
"""
