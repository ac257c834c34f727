"""The built-in plants: wheeled (the paper's robots) and multibody (Drake physics).

Each registers beside its factory (``@block(..., rank=N)``), found by the registry
reading these modules and imported when first named.
"""
