"""Numpy views of the vectors Drake hands to a system's callbacks (docs/performance.md).

A Python callback pays for every call into Drake (1-5 us each). The systems of this
package therefore fetch a numpy *view* of each vector they read or write once, keep it,
and fetch it again only when Drake hands over a different object:

* an input port is read with `InputPort.EvalBasicVector` (one call, no copy); the view of
  its value is kept while Drake returns the same vector (`InputView`);
* the discrete-state update buffer, the numeric parameters, the continuous state and the
  derivative buffer are kept while the callback's context (and buffer) are the same
  Python objects;
* every system forgets its views at initialization (`Simulator.Initialize`), so a new
  Simulator, or a context that reuses the memory of a freed one, binds afresh;
* views are kept only while `trusted_views` is active, which `simulate` holds around its
  Simulator: there the contexts and buffers live as long as the views. Outside it (a
  test or a script calling `CalcTimeDerivatives` or `Eval` on contexts it makes and
  drops), every call fetches fresh views. An identity check alone cannot tell a freed
  context from a new one: pybind11 hands back the kept Python wrapper for a new C++
  object at a freed one's address, and a kept view would then read and write freed
  memory. Every kept view also keeps that wrapper alive (a view's `base` is the wrapper
  of the vector it shows), so outside `trusted_views` a callback lets go of all its views
  when it returns (`releases_views`), and leaving `trusted_views` does the same.

`numpy_view` asserts that what is kept is a view of Drake's memory, not a copy: writing
to a copy would silently lose the update.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import numpy as np
from pydrake.systems.framework import Context, Diagram, InputPort, System


def numpy_view(array: np.ndarray) -> np.ndarray:
    """`array`, after asserting that it is a view of memory it does not own."""
    assert not array.flags.owndata and array.base is not None, "not a view of Drake's memory"
    return array


class InputView:
    """The value of a vector input port as a (read-only) numpy view, without a copy."""

    __slots__ = ("port", "trusted", "_vector", "_value")

    def __init__(self, port: InputPort) -> None:
        self.port = port
        self.trusted = False  # set by `trusted_views`: keep the view between reads
        self._vector = None
        self._value: np.ndarray | None = None

    def read(self, context: Context) -> np.ndarray:
        """The port's value in `context` (evaluated; a view kept while Drake's vector is)."""
        vector = self.port.EvalBasicVector(context)
        if not self.trusted:
            return vector.get_value()
        if vector is not self._vector:
            self._vector = vector
            self._value = numpy_view(vector.get_value())
        return self._value

    def forget(self) -> None:
        """Drop the kept view (the next read fetches it again)."""
        self._vector = None
        self._value = None


class KeptViews:
    """Mixin of the systems that keep views: `_views_trusted` gates every kept view.

    A system checks `self._views_trusted` before it reuses a kept view; `trust_views`
    switches it (and its `InputView`s) on and off and forgets what was kept.
    """

    _views_trusted = False
    _bound: tuple = (None, None)

    def _stale(self, context: Context, buffer: object) -> bool:
        """True if the views kept for (context, buffer) must be fetched again."""
        bound = self._bound
        return not self._views_trusted or bound[0] is not context or bound[1] is not buffer

    def _forget_views(self, context: Context | None) -> None:  # overridden by systems
        pass

    def trust_views(self, trusted: bool) -> None:
        """Keep views between callbacks (True) or fetch them at every callback (False)."""
        self._views_trusted = trusted
        for value in vars(self).values():
            if isinstance(value, InputView):
                value.trusted = trusted
        self._drop_views()

    def _drop_views(self) -> None:
        """Let go of every kept view of Drake's memory (and so of the wrappers behind it)."""
        self._forget_views(None)
        self._bound = (None, None)
        for name, value in list(vars(self).items()):
            if isinstance(value, InputView):
                value.forget()
            elif (
                isinstance(value, np.ndarray)
                and not value.flags.owndata
                and not isinstance(value.base, np.ndarray)
            ):
                setattr(self, name, None)


def releases_views(method: Callable) -> Callable:
    """Decorates a callback of a `KeptViews` system: outside `trusted_views`, the views it
    bound are let go of when it returns, so none outlives the context it looks at."""

    @functools.wraps(method)
    def callback(self: KeptViews, *args: object) -> object:
        try:
            return method(self, *args)
        finally:
            if not self._views_trusted:
                self._drop_views()

    return callback


def _leaf_systems(system: System) -> Iterator[System]:
    if isinstance(system, Diagram):
        for sub in system.GetSystems():
            yield from _leaf_systems(sub)
    else:
        yield system


@contextmanager
def trusted_views(diagram: System) -> Iterator[None]:
    """While active, the diagram's systems keep their views between callbacks.

    Hold it only while one Simulator owns the contexts that the diagram's callbacks see
    (as `simulate` does), so that no kept view outlives the memory it looks at.
    """
    kept = [s for s in _leaf_systems(diagram) if isinstance(s, KeptViews)]
    for s in kept:
        s.trust_views(True)
    try:
        yield
    finally:
        for s in kept:
            s.trust_views(False)
