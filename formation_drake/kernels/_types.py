"""numba types of the kernels' arguments: Drake hands inputs over as read-only views."""

from __future__ import annotations

import numpy as np
from numba import types

# Read-only C-contiguous float vector (an input port, a context value); a writable array
# converts to it.
RO = types.Array(types.float64, 1, "C", readonly=True)
RO2 = types.Array(types.float64, 2, "C", readonly=True)
RO3 = types.Array(types.float64, 3, "C", readonly=True)
# Writable C-contiguous float vector or matrix (an output, a discrete-state update).
RW = types.float64[::1]
RW2 = types.float64[:, ::1]
I8_2 = types.Array(types.int8, 2, "C", readonly=True)
F8 = types.float64
I8 = types.int64
VOID = types.void

# What an elemental law takes and returns: one robot's number inside a compiled loop, or
# a vector of all robots' numbers in plain numpy.
Values = float | np.ndarray
