"""Learning environments on the diagram `run` builds (docs/learning.md).

`FormationEnv` is a Gymnasium environment on Drake's `pydrake.gym.DrakeGymEnv`;
`FormationParallelEnv` a PettingZoo ``ParallelEnv`` with one agent per robot over the
same environment. Importing this package registers the Gymnasium ids (Gymnasium 1.x has
no plugin entry-point group any more, so registration happens here, on import)::

    import gymnasium, formation_drake.envs
    env = gymnasium.make("formation_drake/Formation-v0", scenario="triangle_curve")
    env = gymnasium.make("formation_drake/TriangleLine-v0")   # one id per shipped scenario

or, without the import, ``gymnasium.make("formation_drake.envs:formation_drake/Formation-v0")``.
Needs the optional dependencies: ``pip install -e ".[rl]"``.
"""

from __future__ import annotations

try:
    import gymnasium
    import pettingzoo  # noqa: F401  (the ParallelEnv's base)
except ImportError as _missing:
    raise ImportError(
        f"formation_drake.envs needs gymnasium and pettingzoo ({_missing.name} is not "
        'installed): pip install -e ".[rl]"'
    ) from None

from formation_drake.envs.formation_env import (
    DEFAULT_REWARD_WEIGHTS,
    FormationEnv,
    FormationEnvError,
)
from formation_drake.envs.parallel import FormationParallelEnv, parallel_env
from formation_drake.scenario import shipped_scenarios

NAMESPACE = "formation_drake"
ENTRY_POINT = "formation_drake.envs.formation_env:FormationEnv"


def env_id(scenario: str) -> str:
    """The Gymnasium id of a shipped scenario: triangle_line -> formation_drake/TriangleLine-v0."""
    return f"{NAMESPACE}/{''.join(part.capitalize() for part in scenario.split('_'))}-v0"


def register_envs() -> list[str]:
    """Register formation_drake/Formation-v0 and one id per shipped scenario; their ids."""
    ids = [f"{NAMESPACE}/Formation-v0"]
    if ids[0] not in gymnasium.registry:
        gymnasium.register(ids[0], entry_point=ENTRY_POINT)
    for name in shipped_scenarios():
        ids.append(env_id(name))
        if ids[-1] not in gymnasium.registry:
            gymnasium.register(ids[-1], entry_point=ENTRY_POINT, kwargs={"scenario": name})
    return ids


ENV_IDS = register_envs()

__all__ = [
    "DEFAULT_REWARD_WEIGHTS",
    "ENV_IDS",
    "FormationEnv",
    "FormationEnvError",
    "FormationParallelEnv",
    "env_id",
    "parallel_env",
    "register_envs",
]
