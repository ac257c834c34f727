"""One run of a study, by value: a scenario with overrides, seed, blocks and duration.

A `RunSpec` is what `compare`, `sweep` and `run` hand to the pipeline
(formation_drake/pipeline/); `prepare_scenario` is the one place that turns it into a
validated `Scenario` (the verbs' options, README "The verbs").
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import typing
from collections.abc import Mapping
from dataclasses import dataclass

from formation_drake.blocks import BlockSpec
from formation_drake.errors import UserError

RUN_ID_LENGTH = 12


@dataclass(frozen=True)
class RunSpec:
    """One run: a scenario with overrides, a seed, a controller, a plant, a duration.

    Args:
        scenario: shipped scenario name or YAML path, as given to `load_scenario`.
        overrides: (dotted field, YAML value text) pairs applied in order
            (``("controller.rate_hz", "500")``).
        seed: sets ``simulation.seed`` and applies the scenario's ``randomization``
            section: realisation `seed` of its start jitter, phases and sensor noise
            (`formation_drake.builder.randomization.seeded`; ``run --seed`` gives the same run);
            None (``run`` without ``--seed``): the nominal scenario, as its file says.
        controller: the controller block: a name (sets ``controller.name``) or a
            `formation_drake.blocks.BlockSpec` (name, params, label;
            `formation_drake.scenario.apply_block_spec`), applied before the overrides;
            None keeps the scenario's. A BlockSpec's ``safety_filter`` sets the
            scenario's ``safety_filter`` with it.
        duration: sets ``simulation.duration`` [s]; None keeps the scenario's.
        plant: the plant block, as `controller` (None keeps the scenario's).
        block_files: (absolute path, text) of the block files the run names
            (`registry.file_texts`), so that a worker on another machine can load them.
    """

    scenario: str
    overrides: tuple[tuple[str, str], ...] = ()
    seed: int | None = 0
    controller: str | BlockSpec | None = None
    duration: float | None = None
    block_files: tuple[tuple[str, str], ...] = ()
    plant: str | BlockSpec | None = None

    def __post_init__(self) -> None:
        # Normalise so that equal runs get equal ids: lists -> tuples, 1 -> 1.0 s.
        pairs = tuple((str(k), str(v)) for k, v in self.overrides)
        object.__setattr__(self, "overrides", pairs)
        object.__setattr__(self, "scenario", str(self.scenario))
        if self.seed is not None:
            object.__setattr__(self, "seed", int(self.seed))
        if self.duration is not None:
            object.__setattr__(self, "duration", float(self.duration))
        files = tuple((str(p), str(t)) for p, t in self.block_files)
        object.__setattr__(self, "block_files", files)
        c = self.controller
        if (
            isinstance(c, BlockSpec)
            and not c.params
            and c.label is None
            and c.safety_filter is None
        ):
            object.__setattr__(self, "controller", c.name)  # the same run id as the name

    @property
    def label(self) -> str | None:
        """The controller's label in tables and figures (None: the block's own name)."""
        c = self.controller
        if isinstance(c, BlockSpec):
            return c.label
        return None

    @property
    def run_id(self) -> str:
        """A short hash of every field, the same in every process and on every machine.

        A block file counts by its text: an edited file is a new run.
        """
        c = self.controller
        if isinstance(c, BlockSpec):
            f = c.safety_filter
            c = {"name": c.name, "params": c.params, "label": c.label}
            if f is not None:  # only when given: the ids of the studies stay
                c["safety_filter"] = {"name": f.name, "params": f.params}
        fields: dict = {
            "scenario": self.scenario,
            "overrides": [list(p) for p in self.overrides],
            "seed": self.seed,
            "controller": c,
            "duration": self.duration,
        }
        if self.plant is not None:  # only when given: the ids of the studies stay
            p = self.plant
            fields["plant"] = (
                {"name": p.name, "params": p.params, "label": p.label}
                if isinstance(p, BlockSpec)
                else p
            )
        if self.block_files:
            fields["block_files"] = [
                [p, hashlib.sha256(t.encode()).hexdigest()] for p, t in self.block_files
            ]
        canonical = json.dumps(
            fields,
            sort_keys=True,
            separators=(",", ":"),
        )
        return hashlib.sha256(canonical.encode("utf-8")).hexdigest()[:RUN_ID_LENGTH]


def scenario_field_paths() -> list[str]:
    """Every settable dotted field of a scenario (``controller.rate_hz``, ...)."""
    from formation_drake.scenario import Scenario

    out: list[str] = []

    def walk(tp: type, prefix: str) -> None:
        for name, sub in typing.get_type_hints(tp).items():
            path = f"{prefix}{name}"
            if dataclasses.is_dataclass(sub):
                walk(sub, f"{path}.")
            else:
                out.append(path)

    walk(Scenario, "")
    return out


def prepare_scenario(
    spec: RunSpec, base: object = None, options: Mapping[str, str] | None = None
) -> object:
    """The validated `Scenario` of `spec`: load, blocks, overrides, duration, seed.

    The seed is applied as `randomization.seeded` does (``randomization.enabled`` on), so
    seed k of a batch is ``run --seed k`` of the same scenario and overrides.

    Args:
        spec: the run.
        base: an already loaded scenario of `spec.scenario` to start from (copied), so
            that validating many specs parses the YAML once.
        options: the command-line option that gave each block ("controller" ->
            "--controller"), named in front of a block's error.

    Raises:
        UserError: naming the bad field or value.
    """
    from formation_drake.scenario import (
        apply_block_spec,
        apply_override,
        load_scenario,
        validate_scenario,
    )

    s = copy.deepcopy(base) if base is not None else load_scenario(spec.scenario)
    # The blocks first, so that the overrides set the chosen block's params.
    for group, c in (("controller", spec.controller), ("plant", spec.plant)):
        if c is None:
            continue
        try:
            apply_block_spec(s, group, c if isinstance(c, BlockSpec) else BlockSpec(c))
        except UserError as e:
            if options and group in options:
                raise UserError(f"{options[group]}: {e}") from None
            raise
        if isinstance(c, BlockSpec) and c.safety_filter is not None:
            apply_block_spec(s, "safety_filter", c.safety_filter)
    for key, value in spec.overrides:
        apply_override(s, key, value)
    if spec.duration is not None:
        s.simulation.duration = spec.duration
    if spec.seed is not None:  # as randomization.seeded does
        s.simulation.seed = spec.seed
        s.randomization.enabled = True
    validate_scenario(s)
    return s
