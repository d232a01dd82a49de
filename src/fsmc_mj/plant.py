"""The simulated plant: the MuJoCo model a scenario runs on.

`build_model` compiles the scenario's MJCF (default models/two_link.xml) and sets
the physics step and integrator. `model_check` compares MuJoCo's dynamics with the
paper's eq. (8) (`fsmc_mj.model`): the plant must *be* the paper's arm.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from fsmc_mj import model as paper_model
from fsmc_mj.errors import UserError

if TYPE_CHECKING:
    from fsmc_mj.scenario import Scenario

INTEGRATORS = {
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}
JOINT_NAMES = ("joint1", "joint2")


def default_model_path() -> Path:
    """models/two_link.xml: from the source tree, else the copy installed in the package."""
    here = Path(__file__).resolve().parent
    for candidate in (here.parents[1] / "models", here / "models"):
        path = candidate / "two_link.xml"
        if path.is_file():
            return path
    raise FileNotFoundError("models/two_link.xml is missing from the installation")


def build_model(scenario: Scenario) -> mujoco.MjModel:
    """The MjModel the scenario runs on.

    Raises
    ------
    UserError
        If the MJCF does not compile or lacks the joints and motors of the arm.
    """
    path = scenario.plant_path
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        raise UserError(f"MJCF does not compile: {exc}", file=str(path)) from None
    check_arm(model, str(path))
    model.opt.timestep = scenario.timestep
    model.opt.integrator = INTEGRATORS[scenario.integrator]
    return model


def check_arm(model: mujoco.MjModel, where: str) -> None:
    """Require two hinge joints ``joint1``, ``joint2``, each driven by one actuator."""
    for i, name in enumerate(JOINT_NAMES):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid != i or model.jnt_type[jid] != mujoco.mjtJoint.mjJNT_HINGE:
            raise UserError(f"MJCF must have hinge joint {name!r} as joint {i}", file=where)
    if model.nu != 2 or list(model.actuator_trnid[:, 0]) != [0, 1]:
        raise UserError("MJCF must have one actuator per joint, joint1's first", file=where)
    # The fault layer rewrites gain and bias: the actuators must be plain motors.
    plain = (
        (model.actuator_gaintype == mujoco.mjtGain.mjGAIN_FIXED)
        & (model.actuator_biastype == mujoco.mjtBias.mjBIAS_NONE)
        & (model.actuator_dyntype == mujoco.mjtDyn.mjDYN_NONE)
    )
    if not plain.all():
        raise UserError("MJCF actuators must be <motor> (fixed gain, no bias, no dynamics)",
                        file=where)


@dataclass(frozen=True)
class ModelCheck:
    """Largest absolute differences between MuJoCo and eq. (8) over sampled states."""

    mass_matrix: float
    coriolis: float
    gravity: float
    states: int

    @property
    def worst(self) -> float:
        return max(self.mass_matrix, self.coriolis, self.gravity)


def model_check(
    model: mujoco.MjModel,
    params: paper_model.ModelParams = paper_model.PAPER,
    states: int = 1000,
    seed: int = 0,
) -> ModelCheck:
    """Compare MuJoCo's M (``mj_fullM``), bias forces and gravity with eq. (8).

    Gravity is MuJoCo's bias force at zero velocity; the Coriolis term is the
    bias force minus gravity, compared with :math:`B(q, \\dot q)\\dot q`.
    States are drawn uniformly: q in [-π, π], q̇ in [-10, 10] rad/s.
    """
    rng = np.random.default_rng(seed)
    data = mujoco.MjData(model)
    full = np.zeros((model.nv, model.nv))
    worst = {"M": 0.0, "B": 0.0, "G": 0.0}
    for _ in range(states):
        q = rng.uniform(-np.pi, np.pi, 2)
        qdot = rng.uniform(-10.0, 10.0, 2)
        data.qpos[:] = q
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        grav = data.qfrc_bias.copy()
        data.qvel[:] = qdot
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, full)
        coriolis = paper_model.coriolis_matrix(q, qdot, params) @ qdot
        worst["M"] = max(worst["M"], float(np.abs(full - paper_model.mass_matrix(q, params)).max()))
        worst["B"] = max(worst["B"], float(np.abs(data.qfrc_bias - grav - coriolis).max()))
        worst["G"] = max(worst["G"], float(np.abs(grav - paper_model.gravity(q, params)).max()))
    return ModelCheck(worst["M"], worst["B"], worst["G"], states)
