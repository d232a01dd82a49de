"""What an arm MJCF must have, and the joints it has.

The joint set of a run comes from its plant's MJCF: `joint_names` (one per degree of
freedom, in qpos order) is the order of q, q̇ and every per-joint array and YAML list.
`check_arm` refuses, in one line, a model the fault layer cannot drive (docs/model.md).
"""

from __future__ import annotations

import functools
import importlib.util
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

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


def dm_control_file(*parts: str) -> Path:
    """A file of the installed dm_control package, found without importing it."""
    spec = importlib.util.find_spec("dm_control")
    if spec is None or spec.origin is None:
        raise UserError("dm_control is not installed: the plants it ships "
                        "(plant.builtin: jaco) need it")
    return Path(spec.origin).parent.joinpath(*parts)


@dataclass(frozen=True)
class Builtin:
    """A plant by name (``plant.builtin``): where its MJCF is and the defaults it
    brings.

    ``torque_limit``: the default ``plant.torque_limit``, N·m per joint (None: none).
    ``home``: the default ``initial.q``, per joint (None: zero).
    ``payload_site``: the default ``plant.payload_site``, where a payload is welded.
    """

    mjcf: Callable[[], Path]
    torque_limit: tuple[float, ...] | None = None
    home: tuple[float, ...] | None = None
    payload_site: str = "tip"


#: Every plant by name (docs/model.md); ``two_link`` is the plant of a scenario that
#: names none. The Jaco's limits are the peak torques dm_control's
#: entities/manipulators/kinova/jaco_arm.py gives (Kinova's datasheet): 30.5 N·m on
#: joints 1-3, 6.8 N·m on joints 4-6. Its home pose leans the upper arm 45° from upright
#: (joint_2 = 3π/4; π is upright) with the forearm at a right angle to it (joint_3 = π/2)
#: and the wrist at zero: inside the joint ranges (q = 0 folds the arm through itself,
#: outside the ranges of joint_2 and joint_3), free of contacts, and loading joint_2
#: with 3.6 N·m of gravity, more than its friction loss holds.
BUILTINS: dict[str, Builtin] = {
    "two_link": Builtin(default_model_path),
    "jaco": Builtin(lambda: dm_control_file("third_party", "kinova", "jaco_arm.xml"),
                    torque_limit=(30.5, 30.5, 30.5, 6.8, 6.8, 6.8),
                    home=(0.0, 3 * math.pi / 4, math.pi / 2, 0.0, 0.0, 0.0),
                    payload_site="wristsite"),
}


def joint_names(model: mujoco.MjModel) -> tuple[str, ...]:
    """The arm's joints by name, in the order of q, q̇ and every per-joint array."""
    return tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
                 for j in range(model.njnt))


def with_motors(path: Path, torque_limit: tuple[float, ...] | None = None) -> str:
    """The MJCF of ``path`` with one torque motor per joint added (MuJoCo's `MjSpec`):
    for a model that has no actuators, such as dm_control's Jaco.

    Motor i drives joint i, named as it: a plain motor (fixed gain 1, no bias, no
    activation dynamics) with gear 1, in group 0, with ctrl and activation unlimited,
    so that `check_arm` holds and the fault layer drives it like any arm's;
    ``torque_limit`` L gives motor i ``forcerange = [-L_i, L_i]``, else its force is
    unlimited. Each of these is set, so no ``<default>`` actuator value of the file
    applies. The asset folders are made absolute: the text compiles on its own where
    the file's assets are (logs attach it, and replays compile it from the text).
    """
    spec = mujoco.MjSpec.from_file(str(path))
    unlimited, limited = mujoco.mjtLimited.mjLIMITED_FALSE, mujoco.mjtLimited.mjLIMITED_TRUE
    for i, joint in enumerate(spec.joints):
        motor = spec.add_actuator(name=joint.name, target=joint.name,
                                  trntype=mujoco.mjtTrn.mjTRN_JOINT)
        motor.set_to_motor()
        motor.gainprm = [1.0] + [0.0] * (len(motor.gainprm) - 1)
        motor.gear = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        motor.group = 0
        motor.ctrllimited = motor.actlimited = unlimited
        motor.damping = [0.0] * len(motor.damping)
        motor.armature = motor.delay = 0.0
        if torque_limit is None:
            motor.forcelimited, motor.forcerange = unlimited, [0.0, 0.0]
        else:
            motor.forcelimited = limited
            motor.forcerange = [-torque_limit[i], torque_limit[i]]
    folder = path.resolve().parent
    spec.meshdir = str(folder / spec.meshdir)
    spec.texturedir = str(folder / spec.texturedir)
    return spec.to_xml()


class Arm(NamedTuple):
    """An arm compiled from its MJCF file (`arm_model`)."""

    model: mujoco.MjModel
    #: The MJCF text ``model`` was compiled from.
    xml: str
    #: Whether the motors are `with_motors`' (the file has no actuators).
    motors_added: bool


def arm_model(path: Path, torque_limit: tuple[float, ...] | None = None) -> Arm:
    """The arm of the MJCF file ``path``, checked (`check_arm`), and the MJCF text it
    was compiled from: the file itself, or `with_motors` of it (with ``torque_limit``)
    when it has no actuators.

    Raises
    ------
    UserError
        If the file does not compile, is not an arm or is not UTF-8 text.
    """
    where = str(path)
    model = compiled(lambda: mujoco.MjModel.from_xml_path(where), where)
    check_joints(model, where)  # the motors added below are named as the joints
    added = model.nu == 0
    if added:
        xml = with_motors(path, torque_limit)
        model = compiled(lambda: mujoco.MjModel.from_xml_string(xml), where)
    else:
        try:
            xml = path.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:  # MuJoCo compiles it, but logs attach it as text
            raise UserError(f"MJCF is not UTF-8 text (byte {exc.start})", file=where) from None
    check_arm(model, where)
    return Arm(model, xml, added)


#: A joint's range, or None for an unlimited joint.
Range = tuple[float, float] | None


class ArmFacts(NamedTuple):
    """What a scenario's validation asks of its plant's MJCF (`file_facts`): the joints,
    and what the plant variants need (`fsmc_mj.core.scenario.PlantConfig`)."""

    #: `joint_names`.
    joints: tuple[str, ...]
    #: The range of each joint (None: unlimited).
    ranges: tuple[Range, ...]
    #: The unit of each joint's position: rad for a hinge, m for a slide.
    units: tuple[str, ...]
    #: The named sites, each with whether a joint moves it (False: fixed to the world).
    sites: tuple[tuple[str, bool], ...]
    #: The named bodies.
    bodies: frozenset[str]
    #: Per joint, whether its link (the body of the joint) is drawn by meshes.
    meshed: tuple[bool, ...]
    #: Whether the compiler computes every inertia from the geoms
    #: (``inertiafromgeom='true'``), ignoring the ``<inertial>`` elements.
    inertia_from_geom: bool


def model_facts(model: mujoco.MjModel, path: Path) -> ArmFacts:
    """The `ArmFacts` of ``model``, compiled from the MJCF file ``path`` (the compiler
    options come from the file: a compiled model keeps none)."""
    spec = mujoco.MjSpec.from_file(str(path))
    ranges = tuple((float(lo), float(hi)) if limited else None
                   for limited, (lo, hi) in zip(model.jnt_limited, model.jnt_range, strict=True))
    # A body welded to the world (weld id 0) moves with no joint.
    sites = tuple((model.site(s).name, bool(model.body_weldid[model.site_bodyid[s]]))
                  for s in range(model.nsite) if model.site(s).name)
    bodies = frozenset(model.body(b).name for b in range(model.nbody))
    mesh = mujoco.mjtGeom.mjGEOM_MESH
    meshed = tuple(bool((model.geom_type[model.geom_bodyid == body] == mesh).any())
                   for body in model.jnt_bodyid)
    from_geom = spec.compiler.inertiafromgeom == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE
    units = tuple("m" if kind == mujoco.mjtJoint.mjJNT_SLIDE else "rad"
                  for kind in model.jnt_type)
    return ArmFacts(joint_names(model), ranges, units, sites, bodies, meshed, from_geom)


@functools.lru_cache(maxsize=64)
def _file_facts(path: Path, stamp: tuple[int, int]) -> ArmFacts:
    return model_facts(arm_model(path).model, path)


def file_facts(path: Path) -> ArmFacts:
    """The `ArmFacts` of the arm of the MJCF file ``path`` (compiled and checked once per
    file version).

    Raises
    ------
    UserError
        If the file does not compile or is not an arm (`arm_model`).
    """
    stat = path.stat()
    return _file_facts(path, (stat.st_mtime_ns, stat.st_size))


def file_joints(path: Path) -> tuple[str, ...]:
    """`joint_names` of the MJCF file ``path`` (`file_facts`)."""
    return file_facts(path).joints


def file_ranges(path: Path) -> tuple[Range, ...]:
    """The ranges of the joints of `file_joints` (None: unlimited)."""
    return file_facts(path).ranges


def check_joints(model: mujoco.MjModel, where: str) -> None:
    """Require n ≥ 1 named hinge or slide joints (`check_arm`'s joints).

    Raises
    ------
    UserError
        Naming the first joint that does not fit.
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


def check_arm(model: mujoco.MjModel, where: str) -> None:
    """Require an arm: n ≥ 1 named hinge or slide joints (`check_joints`) and n plain
    motors, actuator i driving joint i through a joint transmission (the order of q, of
    the torques and of every per-joint value), each with a nonzero gear and gain, no
    ``ctrlrange`` and in an enabled actuator group; actuation enabled; no joint
    ``actuatorfrcrange`` or ``actuatorgravcomp``.

    Raises
    ------
    UserError
        Naming the first option, joint or actuator that does not fit.
    """
    check_joints(model, where)
    names = joint_names(model)
    if model.nu != model.njnt:
        raise UserError(f"MJCF has {model.njnt} joints and {model.nu} actuators: an arm needs "
                        "one motor per joint", file=where)
    if model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_ACTUATION:
        raise UserError("MJCF disables actuation (option flag actuation='disable'): its "
                        "motors would apply no torque", file=where)
    for i in range(model.nu):
        actuator = model.actuator(i)
        label = repr(actuator.name) if actuator.name else str(i)
        if model.actuator_trntype[i] != mujoco.mjtTrn.mjTRN_JOINT:
            raise UserError(f"actuator {label} must be a joint transmission (joint=, driving "
                            f"joint {names[i]!r})", file=where)
        if model.actuator_trnid[i, 0] != i:
            raise UserError(f"actuator {label} must drive joint {names[i]!r} (actuator i "
                            "drives joint i, in document order)", file=where)
        # MuJoCo can disable actuator groups 0-30 (option actuatorgroupdisable).
        group = int(model.actuator_group[i])
        if 0 <= group <= 30 and model.opt.disableactuator & (1 << group):
            raise UserError(f"actuator {label} is in group {group}, which option "
                            "actuatorgroupdisable disables: it would apply no torque",
                            file=where)
        # The fault layer rewrites gain and bias: the actuators must be plain motors.
        if (model.actuator_gaintype[i] != mujoco.mjtGain.mjGAIN_FIXED
                or model.actuator_biastype[i] != mujoco.mjtBias.mjBIAS_NONE
                or model.actuator_dyntype[i] != mujoco.mjtDyn.mjDYN_NONE):
            raise UserError(f"actuator {label} must be a <motor> (fixed gain, no bias, "
                            "no activation dynamics)", file=where)
        # ctrlrange clamps the command before the fault layer's gain: a gain fault would
        # scale a clamped command, which no fault model says. forcerange clamps after.
        if model.actuator_ctrllimited[i]:
            raise UserError(f"actuator {label} has a ctrlrange: it would clamp the command "
                            "before a fault's gain (limit the torque with forcerange, or "
                            "plant.torque_limit)", file=where)
        # Commands are joint torques, written as ctrl = u / (gear · gain).
        for what, value in (("gear", model.actuator_gear[i, 0]),
                            ("gain", model.actuator_gainprm[i, 0])):
            if value == 0.0:
                raise UserError(f"actuator {label} has {what} 0: it applies no torque",
                                file=where)
    for j in range(model.njnt):
        # Gravity compensation through the actuators would add to the applied torque
        # what no command asked for.
        if model.jnt_actgravcomp[j]:
            raise UserError(f"joint {names[j]!r} has actuatorgravcomp: its actuator's "
                            "torque would include gravity compensation no command asked "
                            "for", file=where)
        # A joint's actuator force range caps the torque unseen by plant.torque_limit.
        if model.jnt_actfrclimited[j]:
            raise UserError(f"joint {names[j]!r} has an actuatorfrcrange: it would cap the "
                            "applied torque (limit it with the actuator's forcerange, or "
                            "plant.torque_limit)", file=where)
