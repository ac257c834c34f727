"""Numpy views of the vectors Drake hands to a system's callbacks (issue #12).

A Python callback pays for every call into Drake (1-5 us each). The systems of this
package therefore fetch a numpy *view* of each vector they read or write once, keep it,
and fetch it again only when Drake hands over a different object:

* an input port is read with `InputPort.EvalBasicVector` (one call, no copy); the view of
  its value is kept while Drake returns the same vector (`InputView`);
* the discrete-state update buffer, the numeric parameters, the continuous state and the
  derivative buffer are kept while the callback's context (and buffer) are the same
  Python objects;
* every system forgets its views at initialization (`Simulator.Initialize`), so a new
  Simulator, or a context that reuses the memory of a freed one, binds afresh.

`numpy_view` asserts that what is kept is a view of Drake's memory, not a copy: writing
to a copy would silently lose the update.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Context, InputPort


def numpy_view(array: np.ndarray) -> np.ndarray:
    """`array`, after asserting that it is a view of memory it does not own."""
    assert not array.flags.owndata and array.base is not None, "not a view of Drake's memory"
    return array


class InputView:
    """The value of a vector input port as a (read-only) numpy view, without a copy."""

    __slots__ = ("port", "_vector", "_value")

    def __init__(self, port: InputPort) -> None:
        self.port = port
        self._vector = None
        self._value: np.ndarray | None = None

    def read(self, context: Context) -> np.ndarray:
        """The port's value in `context` (evaluated; a view kept while Drake's vector is)."""
        vector = self.port.EvalBasicVector(context)
        if vector is not self._vector:
            self._vector = vector
            self._value = numpy_view(vector.get_value())
        return self._value

    def forget(self) -> None:
        """Drop the kept view (the next read fetches it again)."""
        self._vector = None
        self._value = None
