"""The built-in plants: wheeled (the paper's robots) and multibody (Drake physics).

Registered in `formation_drake.registry.BUILTINS` as "module:factory" strings, imported
when first named.
"""
