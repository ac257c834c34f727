"""Where a tuner may search a parameter: `SearchRange`, declared with `searchable`.

A config dataclass of a law (laws/) or of a block declares the range of a field next to
its default, in the field's metadata (docs/tuning.md, "What is searched"); the tuner
(formation_drake/tuning/) reads it back under `SEARCH_METADATA`. A foundation module: it
imports nothing of formation_drake, so laws/ and kernels/ stay free of Drake and of the
block machinery (blocks.py re-exports these names for block authors).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SearchRange:
    """Where a tuner may search one parameter of a block's config dataclass.

    Declared next to the parameter's default, in the field's metadata::

        loop_gains: list[float] = field(
            default_factory=lambda: [10.0, 10.0, 10.0], metadata=searchable(1.0, 100.0, log=True)
        )

    A list field is searched element by element (``loop_gains[0]``, ...) within the same
    range; a field of a nested config is named by its dotted path (``fuzzy.q_max[1]``). A
    field without a range is never searched.

    Args:
        low, high: the closed interval searched (low < high); None with `choices`.
        log: sample on a log scale (low > 0).
        integer: the parameter is an integer.
        choices: a finite set of values (numbers, strings or booleans) instead of a range.
        above: a stability condition the parameter must meet, by name: ``"disturbance_bound"``,
            the value must exceed its channel's disturbance bound in the study's scenario
            (docs/fuzzy_gain.md, "Why q_min and q_max"); the tuner raises `low` above it
            unless a --space file gives `low` itself (docs/tuning.md).
    """

    low: float | None = None
    high: float | None = None
    log: bool = False
    integer: bool = False
    choices: tuple = ()
    above: str = ""

    def __post_init__(self) -> None:
        if self.choices:
            if self.low is not None or self.high is not None:
                raise ValueError("SearchRange: give either low/high or choices, not both")
            return
        if self.low is None or self.high is None:
            raise ValueError("SearchRange: needs low and high (or choices)")
        if not self.low < self.high:
            raise ValueError(f"SearchRange: low {self.low} must be below high {self.high}")
        if self.log and self.low <= 0:
            raise ValueError(f"SearchRange: a log range needs low > 0, got {self.low}")


SEARCH_METADATA = "search"


def searchable(
    low: float | None = None,
    high: float | None = None,
    *,
    log: bool = False,
    integer: bool = False,
    choices: tuple | list = (),
    above: str = "",
) -> dict[str, SearchRange]:
    """Field metadata that declares a parameter's search range (`SearchRange`).

    Use as ``dataclasses.field(default=..., metadata=searchable(0.1, 10.0, log=True))``.
    """
    return {SEARCH_METADATA: SearchRange(low, high, log, integer, tuple(choices), above)}
