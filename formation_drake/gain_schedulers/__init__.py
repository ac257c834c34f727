"""The built-in switching-gain schedulers (Fig. 6): fuzzy and constant.

Each registers beside its factory (``@block(..., rank=N)``), found by the registry
reading these modules and imported when first named; a speed-loops block names its scheduler in
`Block.gain_scheduler`.
"""
