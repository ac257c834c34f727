"""Tuning: the search space and scoring of a block's params (search_space.py, pure)
and the Optuna study over them (optuna_study.py); the verb is cli/tune.py.
"""
