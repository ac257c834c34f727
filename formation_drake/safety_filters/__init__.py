"""The built-in safety filters, one file each, each with its own config dataclass.

cbf (decentralized barrier certificates on the torque-level model, docs/safety.md
"Safety filter") is a ``safety_filter`` block between the controller's wheel torques and
the plant. `formation_drake.registry.BUILTINS` registers it as a "module:factory" string,
imported when first named; importing this package registers nothing.
"""
