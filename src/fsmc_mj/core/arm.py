"""What an arm MJCF must have, and the joints it has.

The joint set of a run comes from its plant's MJCF: `joint_names` (one per degree of
freedom, in qpos order) is the order of q, q̇ and every per-joint array and YAML list.
`check_arm` refuses, in one line, a model the fault layer cannot drive (docs/model.md).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path

import mujoco

from fsmc_mj.core import shipped
from fsmc_mj.core.errors import UserError


def compiled(compile_: Callable[[], mujoco.MjModel], where: str) -> mujoco.MjModel:
    """The model ``compile_()`` compiles; MuJoCo's error is one line naming ``where``."""
    try:
        return compile_()
    except ValueError as exc:
        raise UserError(f"MJCF does not compile: {exc}", file=where) from None


def default_model_path() -> Path:
    """models/two_link.xml, where `fsmc_mj.core.shipped` finds the shipped files."""
    return shipped.path("models", "two_link.xml")


def joint_names(model: mujoco.MjModel) -> tuple[str, ...]:
    """The arm's joints by name, in the order of q, q̇ and every per-joint array."""
    return tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
                 for j in range(model.njnt))


@functools.lru_cache(maxsize=64)
def _file_joints(path: Path, stamp: tuple[int, int]) -> tuple[str, ...]:
    where = str(path)
    model = compiled(lambda: mujoco.MjModel.from_xml_path(where), where)
    check_arm(model, where)
    return joint_names(model)


def file_joints(path: Path) -> tuple[str, ...]:
    """`joint_names` of the MJCF file ``path`` (compiled and checked once per file
    version).

    Raises
    ------
    UserError
        If the file does not compile or is not an arm (`check_arm`).
    """
    stat = path.stat()
    return _file_joints(path, (stat.st_mtime_ns, stat.st_size))


def check_arm(model: mujoco.MjModel, where: str) -> None:
    """Require an arm: n ≥ 1 named hinge or slide joints and n plain motors, actuator i
    driving joint i (the order of q, of the torques and of every per-joint value).

    Raises
    ------
    UserError
        Naming the first joint or actuator that does not fit.
    """
    if model.njnt == 0:
        raise UserError("MJCF has no joints: an arm needs hinge or slide joints", file=where)
    moving = {int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)}
    for j in range(model.njnt):
        joint = model.joint(j)
        if not joint.name:  # faults, conditions and logs name the joints
            raise UserError(f"MJCF joint {j} has no name: every joint of an arm needs one",
                            file=where)
        if int(model.jnt_type[j]) not in moving:
            kind = mujoco.mjtJoint(model.jnt_type[j]).name.removeprefix("mjJNT_").lower()
            raise UserError(f"joint {joint.name!r} is a {kind} joint: every joint of an arm "
                            "must be a hinge or a slide", file=where)
    names = joint_names(model)
    if model.nu != model.njnt:
        raise UserError(f"MJCF has {model.njnt} joints and {model.nu} actuators: an arm needs "
                        "one motor per joint", file=where)
    for i in range(model.nu):
        actuator = model.actuator(i)
        label = repr(actuator.name) if actuator.name else str(i)
        if (model.actuator_trntype[i] != mujoco.mjtTrn.mjTRN_JOINT
                or model.actuator_trnid[i, 0] != i):
            raise UserError(f"actuator {label} must drive joint {names[i]!r} (actuator i "
                            "drives joint i, in document order)", file=where)
        # The fault layer rewrites gain and bias: the actuators must be plain motors.
        if (model.actuator_gaintype[i] != mujoco.mjtGain.mjGAIN_FIXED
                or model.actuator_biastype[i] != mujoco.mjtBias.mjBIAS_NONE
                or model.actuator_dyntype[i] != mujoco.mjtDyn.mjDYN_NONE):
            raise UserError(f"actuator {label} must be a <motor> (fixed gain, no bias, "
                            "no dynamics)", file=where)


