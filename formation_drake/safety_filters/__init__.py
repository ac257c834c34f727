"""The built-in safety filters, one file each, each with its own config dataclass.

cbf (decentralized barrier certificates on the torque-level model, docs/safety.md
"Safety filter") is a ``safety_filter`` block between the controller's wheel torques and
the plant. Each registers beside its factory (``@block(..., rank=N)``); the registry reads
these modules to list them and imports one when it is first named; importing
this package registers nothing.
"""
