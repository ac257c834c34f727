# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Tutorial: write a controller, run it, tune it, compare it with the paper's
#
# This notebook goes through the whole loop of a controller study in formation_drake:
#
# 1. write a controller *block* (docs/extending.md): a Drake `LeafSystem` with the
#    `controller` contract's ports, and a config dataclass that declares its parameters,
#    their defaults and where a tuner may search them;
# 2. run it on the paper's three-robot line (`run`);
# 3. tune it with Optuna (`tune`, docs/tuning.md), on training seeds, and read the
#    selected parameters' score on held-out seeds;
# 4. compare the tuned controller with the paper's fuzzy SMC, `fsmc`, on paired seeds
#    (`compare`, docs/comparison.md).
#
# Every step calls the verb's `main` with the arguments you would type in a shell, so
# each cell is also a command line. The budgets are tiny so that the notebook runs in
# well under a minute; the figures appear inline. Its source is `docs/tutorial.py`
# (jupytext percent format), paired with `docs/tutorial.ipynb`.

# %%
import tempfile
import warnings
from pathlib import Path

from IPython.display import Image, display
from tqdm import TqdmWarning

from formation_drake.cli import compare, run, tune

# The verbs' progress bars are for terminals; here they are off (--no-progress).
warnings.filterwarnings("ignore", category=TqdmWarning)

work = Path(tempfile.mkdtemp(prefix="formation-tutorial-"))
# A short variant of the paper's line: no allocation phase (tracking from t = 0), the
# robots near their slots with a small seeded jitter, 3 s per run.
SCENARIO = [
    "triangle_line",
    "--duration",
    "3",
    "--set",
    "allocation.enabled=false",
    "--set",
    "initial.poses=[]",
    "--set",
    "randomization.start_jitter=[0.05,0.05,0.02]",
]

# %% [markdown]
# ## 1. A controller block
#
# Kanayama's kinematic tracking law (1990) computes the speed commands from the error
# in the robot's frame, and two proportional speed loops turn them into wheel torques:
#
# $v_c = v_r \cos e_\theta + K_x e_x$, $\omega_c = \omega_r + v_r (K_y e_y + K_\theta \sin
# e_\theta)$, $u_S = k_v (v_c - v)$, $u_D = k_\omega (\omega_c - \omega)$,
# $u_{R,L} = (u_S \pm u_D)/2$.
#
# The block lives in a file, so that Dask workers can load it too. Its config dataclass
# gives each parameter a comment, a default and a search range (`searchable`).

# %%
BLOCK = '''
"""Kanayama's kinematic law with proportional speed loops: a `controller` block."""

from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import LeafSystem

from formation_drake.blocks import Block, BlockContext, block, searchable


@dataclass
class KanayamaPConfig:
    """Gains of the kinematic law and of the two speed loops."""

    # K_x: along-track gain [1/s].
    k_x: float = field(default=3.0, metadata=searchable(0.5, 10.0, log=True))
    # K_y: cross-track gain [1/m^2].
    k_y: float = field(default=25.0, metadata=searchable(5.0, 100.0, log=True))
    # K_theta: heading gain [1/m].
    k_theta: float = field(default=10.0, metadata=searchable(2.0, 40.0, log=True))
    # Proportional gains of the linear [N s] and angular [N m s] speed loops.
    kp_v: float = field(default=40.0, metadata=searchable(5.0, 200.0, log=True))
    kp_w: float = field(default=4.0, metadata=searchable(0.5, 20.0, log=True))


class KanayamaP(LeafSystem):
    """reference (5N), robot_state (5N) -> wheel_torque (2N), sampled at the control rate."""

    def __init__(self, n: int, period: float, c: KanayamaPConfig) -> None:
        super().__init__()
        self._n, self._c = n, c
        self._ref = self.DeclareVectorInputPort("reference", 5 * n)
        self._state = self.DeclareVectorInputPort("robot_state", 5 * n)
        self._torque = self.DeclareDiscreteState(2 * n)
        self.DeclareStateOutputPort("wheel_torque", self._torque)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def _update(self, context, out) -> None:
        c, n = self._c, self._n
        r = self._ref.Eval(context).reshape(n, 5)
        x = self._state.Eval(context).reshape(n, 5)
        cos, sin = np.cos(x[:, 2]), np.sin(x[:, 2])
        dx, dy = r[:, 0] - x[:, 0], r[:, 1] - x[:, 1]
        e_x, e_y = cos * dx + sin * dy, -sin * dx + cos * dy
        e_th = np.arctan2(np.sin(r[:, 2] - x[:, 2]), np.cos(r[:, 2] - x[:, 2]))
        v_c = r[:, 3] * np.cos(e_th) + c.k_x * e_x
        w_c = r[:, 4] + r[:, 3] * (c.k_y * e_y + c.k_theta * np.sin(e_th))
        u_s, u_d = c.kp_v * (v_c - x[:, 3]), c.kp_w * (w_c - x[:, 4])
        out.set_value(self._torque, np.stack([(u_s + u_d) / 2, (u_s - u_d) / 2], 1).ravel())


@block("controller", name="kanayama_p", config=KanayamaPConfig)
def kanayama_p(ctx: BlockContext) -> Block:
    """The whole controller, configured by controller.params (KanayamaPConfig)."""
    return Block(system=KanayamaP(ctx.num_robots, ctx.period, ctx.config))
'''
block_file = work / "kanayama_p.py"
block_file.write_text(BLOCK)

# %% [markdown]
# ## 2. Run it
#
# `run` builds the closed loop with our block in place of the paper's controller,
# simulates it and writes metrics, figures and a page. Here: seed 0, without Meshcat.

# %%
run.main(
    [*SCENARIO, "--controller", str(block_file), "--seed", "0"]
    + ["--no-meshcat", "--no-wait", "--out", str(work / "run")]
)
display(Image(filename=str(work / "run" / "trajectory.png"), width=600))

# %% [markdown]
# ## 3. Tune it
#
# `tune` searches the five ranges the config declares for the smallest `mean.ave_c`
# (the mean of the five tracking indices) over the training seeds 1000.., then runs the
# selected parameters, and the defaults, on the held-out seed 0. A real study would use
# tens of trials and several seeds; `--workers 0` runs in this process.

# %%
tune.main(
    [*SCENARIO, "--controller", str(block_file), "--trials", "4", "--seeds", "1"]
    + ["--test-seeds", "1", "--workers", "0", "--no-progress", "--out", str(work / "tune")]
)
display(Image(filename=str(work / "tune" / "history.png"), width=600))
print((work / "tune" / "best.yaml").read_text())

# %% [markdown]
# ## 4. Compare it with fsmc
#
# best.yaml is a block spec, `{name: ..., params: {...}, label: kanayama_p_tuned}`, so
# the file itself is an item of `compare --controllers`. Seed k gives both controllers
# the same start poses, disturbance phases and noise; the table holds the paired
# differences against the first item, fsmc.

# %%
compare.main(
    [*SCENARIO, "--controllers", "fsmc", str(work / "tune" / "best.yaml"), "--seeds", "2"]
    + ["--workers", "0", "--no-progress", "--out", str(work / "compare")]
)
display(Image(filename=str(work / "compare" / "position_indices.png"), width=700))
