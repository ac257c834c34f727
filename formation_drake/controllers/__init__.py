"""The built-in controllers, one file each, each with its own config dataclass.

fsmc (the paper's fuzzy sliding-mode speed loops), smc (constant switching gain),
smc_sat (constant gain, boundary layer) and fagntsmc (the paper's comparison "F
algorithm") are all ``speed_loops`` blocks behind the builder's position loop (Fig. 4);
policy is a ``controller`` block that runs a user's Python policy, a learned one, in
place of the position loop (docs/learning.md).
Each registers beside its factory (``@block(..., rank=N)``); the registry reads
these modules to list them and imports one when it is first named; importing
this package registers nothing.
"""
