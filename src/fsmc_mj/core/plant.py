"""The simulated plant: the MuJoCo model a scenario runs on.

`build_model` compiles the scenario's MJCF (default models/two_link.xml), builds the
plant variant its ``plant:`` keys ask for (payload, mass and length scales, joint
damping and friction, torque saturation; docs/model.md) and sets the physics step
and integrator. `model_check` compares MuJoCo's dynamics with the paper's eq. (8)
(`fsmc_mj.core.model`): the default plant must *be* the paper's arm.
"""

from __future__ import annotations

import dataclasses
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, get_args

import mujoco
import numpy as np

from fsmc_mj.core import model as paper_model
from fsmc_mj.core.arm import arm_model, check_arm, compiled, joint_names
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.scenario import (
    PAYLOAD_BODY,
    FrictionFault,
    Integrator,
    IntermittentFault,
    LockFault,
    PlantConfig,
    Scenario,
    joint_context,
    load_scenario,
)

if TYPE_CHECKING:
    from dm_control import mjcf

#: Each `fsmc_mj.core.scenario.Integrator` as MuJoCo's ``mjtIntegrator``.
INTEGRATORS = {name: getattr(mujoco.mjtIntegrator, f"mjINT_{name.upper()}")
               for name in get_args(Integrator)}


def build_model(scenario: Scenario) -> mujoco.MjModel:
    """The MjModel the scenario runs on (see `build_plant`)."""
    return build_plant(scenario)[0]


def build_plant(scenario: Scenario) -> tuple[mujoco.MjModel, str]:
    """The MjModel the scenario runs on and the MJCF text it was compiled from.

    With every ``plant:`` key but ``model`` and ``builtin`` at its default this is the
    MJCF file compiled as it is, with a motor per joint added to a file without
    actuators (`fsmc_mj.core.arm.arm_model`; those motors carry ``torque_limit``).
    Otherwise the file is edited with PyMJCF (`variant_mjcf`) and
    compiled again; joint and actuator names stay, and the result passes the same
    `check_arm`.

    Returns
    -------
    model : mujoco.MjModel
    xml : str
        The MJCF of the variant (the file itself when there is none): what logs attach.

    Raises
    ------
    UserError
        If the MJCF does not compile, lacks the joints and motors of the arm, or
        PyMJCF cannot read it for a variant (whether it can carry the variant is
        checked by `fsmc_mj.core.scenario.load_scenario`).
    """
    path = scenario.plant_path
    where = str(path)
    model, xml, added = arm_model(path, scenario.plant.torque_limit)
    defaults = PlantConfig.model_validate({}, context=joint_context(joint_names(model)))
    # Motors `arm_model` added carry the torque limit already.
    done = {"model": None, "builtin": None, **({"torque_limit": None} if added else {})}
    if scenario.plant.model_copy(update=done) != defaults:
        root = variant_mjcf(path, scenario.plant, model, xml if added else None)
        if added:  # logs attach the text: it must compile on its own, as `with_motors`' does
            xml = with_asset_files(root.to_xml_string(filename_with_hash=False), xml)
        else:
            xml = root.to_xml_string()
        model = compiled(lambda: mujoco.MjModel.from_xml_string(xml, root.get_assets()), where)
        check_arm(model, where)
    model.opt.timestep = scenario.timestep
    model.opt.integrator = INTEGRATORS[scenario.integrator]
    check_mechanics(model, scenario)
    return model, xml


#: Per effect of a mechanical fault, what MuJoCo computes it as and the option flags
#: (MJCF names) that disable it: a lock is a joint limit, friction loss a constraint,
#: damping a passive force.
_VOIDING = {
    "lock": ("joint limits", (("constraint", mujoco.mjtDisableBit.mjDSBL_CONSTRAINT),
                              ("limit", mujoco.mjtDisableBit.mjDSBL_LIMIT))),
    "frictionloss": ("friction loss", (
        ("constraint", mujoco.mjtDisableBit.mjDSBL_CONSTRAINT),
        ("frictionloss", mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS))),
    "damping": ("joint damping", (("damper", mujoco.mjtDisableBit.mjDSBL_DAMPER),)),
}


def check_mechanics(model: mujoco.MjModel, scenario: Scenario) -> None:
    """Refuse a mechanical fault (``lock``, ``friction``, bare or wrapped) whose effect the
    MJCF's options disable: it would silently do nothing.

    Raises
    ------
    UserError
        Naming the entry and the option flag.
    """
    flags = model.opt.disableflags
    for i, fault in enumerate(scenario.faults):
        while isinstance(fault, IntermittentFault):  # the fault it switches
            fault = fault.fault
        needs = ("lock",) if isinstance(fault, LockFault) else (
            [name for name in ("damping", "frictionloss") if getattr(fault, name) > 0]
            if isinstance(fault, FrictionFault) else ())
        for effect in needs:
            what, voiding = _VOIDING[effect]
            for flag, bit in voiding:
                if flags & bit:
                    raise UserError(f"a {fault.kind} fault acts through MuJoCo's {what}, "
                                    f"which the MJCF disables (option flag {flag}='disable')",
                                    file=str(scenario.source_path or "<scenario>"),
                                    key=f"faults.{i}.kind")


def with_asset_files(xml: str, base: str) -> str:
    """PyMJCF's ``xml`` (``to_xml_string(filename_with_hash=False)``), whose compiler
    has lost the asset folders, with the asset folders and files of ``base``, the text
    it was made from (`fsmc_mj.core.arm.with_motors`', whose folders are absolute):
    MJCF that compiles on its own. Only the compiler element and the assets' ``file``
    attributes change, as text, so no number is rewritten."""
    tree, original = ET.fromstring(xml), ET.fromstring(base)
    given = original.find("compiler")
    compiler = tree.find("compiler")
    if compiler is None:
        compiler = ET.SubElement(tree, "compiler")
    for key in ("meshdir", "texturedir"):
        if given is not None and key in given.attrib:
            compiler.set(key, given.attrib[key])
    for kind in ("mesh", "texture", "hfield", "skin"):
        files = {a.get("name"): a.get("file") for a in original.iter(kind) if a.get("file")}
        for asset in tree.iter(kind):
            if asset.get("name") in files:
                asset.set("file", files[asset.get("name")])
    return ET.tostring(tree, encoding="unicode")


def variant_mjcf(path: Path, plant: PlantConfig, base: mujoco.MjModel,
                 xml: str | None = None) -> mjcf.RootElement:
    """The MJCF of ``path`` (or ``xml``, its text as `fsmc_mj.core.arm.arm_model` gives
    it) edited to the plant variant ``plant`` (docs/model.md).

    Values the file may leave to defaults or to its geoms (inertia, damping,
    friction) are read from ``base``, the file compiled as it is, so each edit
    states its result explicitly. Per link i (the body of joint i), with mass
    scale :math:`s_m` and length scale :math:`s_l`:

    .. math::

        m_i \\to s_m m_i, \\quad c_i \\to s_l c_i, \\quad
        I_i \\to s_m s_l^2 I_i, \\quad p \\to s_l p

    where :math:`c_i` is the centre of mass, :math:`I_i` the inertia tensor about
    it and :math:`p` every position in the link's frame (child body, sites, geom
    positions and ``fromto`` ends, joints, cameras, lights): the link is scaled
    uniformly about its frame origin, its mass fixed, then its mass and inertia
    are scaled together. Geom radii are kept (the geoms carry no mass here).
    ``payload_mass`` m adds a body at the (scaled) payload site (``tip``) with mass m and
    zero inertia: a point mass welded to the tip's link. ``joint_damping`` and
    ``joint_friction`` are added to the joints' own ``damping`` and
    ``frictionloss``; ``torque_limit`` L sets each motor's
    ``forcerange = [-L, L] / |gear|``, which MuJoCo applies to gain·ctrl + bias, i.e. to
    the applied joint torque after the fault layer. ``gravity: template`` reverses
    ``option/gravity``, so that MuJoCo's gravity torque is :math:`-G(q)` of
    eq. (8) (the textbook template's sign, `fsmc_mj.core.model.ModelParams.gravity`);
    ``gravity: off`` sets it to zero.

    Parameters
    ----------
    path : Path
        The MJCF file.
    plant : PlantConfig
        The scenario's ``plant:`` section.
    base : mujoco.MjModel
        The arm compiled as it is (not a variant: its values are scaled again).
    xml : str, optional
        The arm's MJCF text, read from ``path``'s folder (default: the file).

    Returns
    -------
    mjcf.RootElement
        The edited model; ``to_xml_string()`` gives its MJCF.

    Raises
    ------
    UserError
        If PyMJCF cannot read the file. That the file can carry the variant is the
        caller's check (`fsmc_mj.core.scenario.PlantConfig.refusal`: a scenario's
        validation makes it).
    """
    where = str(path)
    with warnings.catch_warnings():
        # dm_control probes for a display when imported; building a model needs none.
        warnings.filterwarnings("ignore", module="glfw")
        from dm_control import mjcf
    try:
        root = (mjcf.from_path(where) if xml is None
                else mjcf.from_xml_string(xml, model_dir=str(path.parent)))
    except (KeyError, AttributeError, ValueError) as exc:
        raise UserError(f"plant variants need an MJCF that dm_control.mjcf reads: {exc}",
                        file=where, key="plant") from None
    for i, name in enumerate(joint_names(base)):
        joint = root.find("joint", name)
        link = joint.parent
        mass_scale, length_scale = plant.mass_scale[i], plant.length_scale[i]
        body = int(base.jnt_bodyid[i])
        if (mass_scale, length_scale) != (1.0, 1.0):
            _scale_link(link, base, body, mass_scale, length_scale)
        dof = base.jnt_dofadr[i]
        if plant.joint_damping[i] > 0:
            joint.damping = base.dof_damping[dof] + plant.joint_damping[i]
        if plant.joint_friction[i] > 0:
            joint.frictionloss = base.dof_frictionloss[dof] + plant.joint_friction[i]
    if plant.payload_mass > 0:
        _add_payload(root, plant.payload_mass, plant.site_of_payload)
    if plant.gravity == "template":
        # Reversing gravity turns MuJoCo's gravity torque G(q) into −G(q): the
        # template's M q̈ + B q̇ − w = τ with w the printed G (docs/model.md).
        root.option.gravity = -np.asarray(base.opt.gravity)
    elif plant.gravity == "off":
        root.option.gravity = np.zeros(3)
    if plant.torque_limit is not None:
        # check_arm has made actuator i the motor of joint i, in document order.
        # forcerange bounds the actuator's force, which its gear multiplies.
        for actuator, limit, gear in zip(root.find_all("actuator"), plant.torque_limit,
                                         base.actuator_gear[:, 0], strict=True):
            actuator.forcelimited = "true"
            actuator.forcerange = [-limit / abs(gear), limit / abs(gear)]
    return root


def _scale_link(link: mjcf.Element, base: mujoco.MjModel, body: int, mass_scale: float,
                length_scale: float) -> None:
    """Scale one link's frame contents by ``length_scale``, its mass by ``mass_scale``."""
    for child in (*link.body, *link.site, *link.geom, *link.joint, *link.camera, *link.light):
        if child.pos is not None:
            child.pos = length_scale * child.pos
    for child in (*link.site, *link.geom):
        if child.fromto is not None:
            child.fromto = length_scale * child.fromto
    # The compiled inertia is principal (diagonal in body_iquat): scaling it by a
    # scalar keeps those axes.
    inertial = {
        "pos": length_scale * base.body_ipos[body],
        "quat": base.body_iquat[body].copy(),
        "mass": mass_scale * base.body_mass[body],
        "diaginertia": mass_scale * length_scale**2 * base.body_inertia[body],
    }
    if link.inertial is None:
        link.add("inertial", **inertial)
    else:
        link.inertial.fullinertia = None
        link.inertial.set_attributes(**inertial)


def _add_payload(root: mjcf.RootElement, mass: float, site: str) -> None:
    """Weld a point mass to the body of the site ``site``, at the site (the scenario's
    validation has checked that the site is on a link, `PlantConfig.refusal`)."""
    tip = root.find("site", site)
    pos = np.zeros(3) if tip.pos is None else tip.pos.copy()
    body = tip.parent.add("body", name=PAYLOAD_BODY, pos=pos)
    body.add("inertial", pos=[0, 0, 0], mass=mass, diaginertia=[0, 0, 0])
    # Visual only: no mass (the inertial above wins anyway) and no contacts.
    body.add("geom", name=f"{PAYLOAD_BODY}_geom", type="sphere", size=[0.06], mass=0,
             contype=0, conaffinity=0, rgba=[0.8, 0.2, 0.2, 1])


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
    bias force minus gravity, compared with :math:`B(q, \\dot q)\\dot q`. The
    gravity term is compared in the convention of ``params.gravity``: a plant
    built with ``plant.gravity: template`` must match
    ``ModelParams(gravity="template")``, i.e. :math:`-G(q)`.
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


def check_convention(gravity: str, states: int = 1000, seed: int = 0) -> ModelCheck:
    """`model_check` of the default plant built with ``plant.gravity = gravity``
    against eq. (8) in the same convention (``template``: :math:`-G`).

    Raises
    ------
    UserError
        If ``gravity`` is not a convention (`fsmc_mj.core.model.GRAVITY_CONVENTIONS`).
    """
    if gravity not in paper_model.GRAVITY_CONVENTIONS:
        raise UserError(f"--gravity: unknown convention {gravity!r} (expected one of "
                        f"{', '.join(paper_model.GRAVITY_CONVENTIONS)})")
    scenario = load_scenario({"name": "model-check", "duration": 1.0,
                              "plant": {"gravity": gravity}})
    params = dataclasses.replace(paper_model.PAPER, gravity=gravity)
    return model_check(build_model(scenario), params, states=states, seed=seed)
