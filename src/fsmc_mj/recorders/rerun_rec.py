"""Rerun recordings of a run: saved to ``.rrd``, streamed to a viewer, served, or replayed.

`RerunRecorder` is a `Recorder`. It buffers nothing itself: each block of samples is
sent with ``send_columns`` (one call per series, never ``rr.log`` per sample). `replay`
feeds an MCAP log written by `McapRecorder` through the same recorder, so a replay
and a live run give the same entities and blueprint.

Entity paths (a contract; ``{joint}`` is a joint's name in the plant's MJCF, ``joint1``,
``joint2``, ...; ``{frame}`` the path
of a body: ``world/arm/link1``, ``world/arm/link1/link2``, each body under its parent
as in the URDF; ``{site}`` a site name, ``{geom}`` a geom name or ``geom{id}``):

==================================  =========  ===============================================
path                                when       content
==================================  =========  ===============================================
``world``                           static     ``ViewCoordinates`` right-handed, z up
``world/base/{geom}``               static     geoms of the world body (the base cylinder)
``{frame}``                         sim_time   ``Transform3D``: pose of the body frame in its
                                               parent's (the URDF joint moved by the joint)
``{frame}/{geom}``                  static     ``Capsules3D``/``Cylinders3D``/``Boxes3D``/
                                               ``Ellipsoids3D`` in the body frame; a mesh
                                               geom's ``Mesh3D`` with ``InstancePoses3D``,
                                               its pose in the body frame
``{frame}/{site}``                  sim_time   ``Transform3D``: pose of the site in its body
                                               frame (``world/arm/link1/link2/tip``)
                                    static     ``Points3D`` marker at the site origin
``plots/angle/{joint}/q``           sim_time   ``Scalars``: true angle, rad
``plots/angle/{joint}/q_ref``       sim_time   ``Scalars``: reference angle, rad
``plots/angle/{joint}/q_measured``  sim_time   ``Scalars``: measured angle q̂, rad (a run
                                               with a sensor fault only)
``plots/error/{joint}``             sim_time   ``Scalars``: e = q_ref − q, rad
``plots/torque/{joint}/commanded``  sim_time   ``Scalars``: τ commanded, N·m
``plots/torque/{joint}/applied``    sim_time   ``Scalars``: τ applied by the actuator, N·m
``plots/sliding_surface/{joint}``   sim_time   ``Scalars``: s
``plots/lyapunov/V``                sim_time   ``Scalars``: V = ½ sᵀs
``plots/fault/gain/{joint}``        sim_time   ``Scalars``: actuator gain ρ
``plots/fault/offset/{joint}``      sim_time   ``Scalars``: actuator offset T_off, N·m
``plots/fault/active/{i}``          sim_time   ``Scalars``: lane i, ``i + FAULT_LANE_STEP`` while
                                               ``faults:`` entry i acts, else ``i``
``plots/disturbance/{joint}``       sim_time   ``Scalars``: external torque ω, N·m
``plots/signal/{name}/{joint}``     sim_time   ``Scalars``: the controller's signal NAME
                                               (``RunResult.signals``; a controller that
                                               reports signals only, and a
                                               ``diagnosis:`` run's residual, alarm,
                                               rho_hat, offset_hat)
``run/scenario``                    static     ``TextDocument`` (markdown): resolved scenario
                                               YAML in a fenced block
``run/scenario_file``               static     ``TextDocument`` (markdown): scenario file as
                                               given, in a fenced block
``run/status``                      static     ``TextDocument`` (markdown): ``running``, name
                                               and seed at start; status, seed, samples and
                                               run metadata at finish
``run/metrics``                     static     ``TextDocument`` (markdown): metrics with units,
                                               a column per joint
``run/events``                      sim_time   ``TextLog`` at each fault onset and end
                                               (``fault on: LABEL``), and when a run
                                               diverged or was interrupted
==================================  =========  ===============================================

Every scalar entity also carries a static ``SeriesLines`` (legend name, colour; a fault
window's name is its label, e.g. ``0: gain joint1 [1, 3) s``). The
timeline is ``sim_time``, a duration holding the simulation time rounded to the
nanosecond like the MCAP ``log_time``. Wall-clock time appears only in Rerun's own
recording properties.
"""

from __future__ import annotations

import errno
import math
import re
import socket
import sys
import time
import uuid
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import rerun_bindings

from fsmc_mj.core.arm import joint_names
from fsmc_mj.core.diagnosed import DIAGNOSIS_SIGNALS
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.io import PART, commit_path, start_part
from fsmc_mj.core.metrics import format_value
from fsmc_mj.core.period import CHUNK
from fsmc_mj.core.recording import RunInfo
from fsmc_mj.core.result import RunResult
from fsmc_mj.recorders import Pending, log_time_ns
from fsmc_mj.recorders.mcap_log import run_info
from fsmc_mj.recorders.urdf import (
    FramePoses,
    body_meshes,
    geom_name,
    geom_rgba,
    link_name,
    site_name,
)

__all__ = [
    "DEFAULT_GRPC_PORT",
    "TIMELINE",
    "Eye",
    "RerunRecorder",
    "Series",
    "arm_eye",
    "check_viewer",
    "default_blueprint",
    "recording_id",
    "replay",
    "series",
]

#: The timeline every temporal entity is logged on.
TIMELINE = "sim_time"
#: Port `RerunRecorder` serves on (Rerun's own default).
DEFAULT_GRPC_PORT = 9876
#: Longest wait for the sinks in `RerunRecorder.finish`, s.
FLUSH_TIMEOUT_S = 30.0
#: Rerun's flush error when its file writer stopped (a failed write: full disk, ...).
FILE_WRITER_FAILED = "File-writer thread shut down prematurely"
#: The magic of the footer that ends a complete ``.rrd`` (RRD format 2).
RRD_FOOTER_MAGIC = b"RRF2FOOT"
#: Longest wait for a viewer to accept a connection in `check_viewer`, s.
PROBE_TIMEOUT_S = 3.0
#: Port of a gRPC URL that names none, per scheme (as Rerun reads it).
_DEFAULT_PORTS = {"rerun+http": DEFAULT_GRPC_PORT, "rerun+https": 443, "rerun": 443}
#: Samples per send when only saving an ``.rrd``: fewer, larger ``send_columns`` calls
#: (the file is complete only at `RerunRecorder.finish` anyway). Streaming sends every
#: block `simulate` writes (`fsmc_mj.core.period.CHUNK` samples), so a viewer follows the run.
FILE_BATCH = 20_000
#: Entity of the 0/1 window of fault entry ``i`` (``plots/fault/active/{i}``).
FAULT_ACTIVE = "plots/fault/active"

# uuid5 namespace of recording ids: fixed, so that ids are stable across versions.
_RECORDING_NAMESPACE = uuid.uuid5(uuid.NAMESPACE_URL, "fsmc_mj/rerun-recording")

_BLUE, _ORANGE, _GREEN, _RED, _PURPLE = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
)
#: Colour of each joint where the joints share a view, joint i taking colour i (cycling):
#: the ten of matplotlib's ``tab10``, so that an arm of up to ten joints has a colour each.
_JOINT_COLORS = (_BLUE, _GREEN, _PURPLE, _ORANGE, _RED, (140, 86, 75), (227, 119, 194),
                 (127, 127, 127), (188, 189, 34), (23, 190, 207))
#: Line width of the measured angle, UI points (wider than the other series').
MEASURED_WIDTH = 4.0
#: Colours of the fault windows, entry i taking colour i (cycling).
_FAULT_COLORS = (_RED, _ORANGE, _PURPLE, _GREEN, _BLUE)


@dataclass(frozen=True)
class Series:
    """One plotted scalar signal.

    Attributes
    ----------
    path : str
        Entity path.
    source : str
        `RunResult` array it comes from, ``"V"`` for ½ sᵀs, or ``"signal:NAME"`` for the
        controller's signal NAME (``RunResult.signals``).
    column : int or None
        Joint column of ``source`` (None for ``V``, which is one value per sample).
    label : str
        Legend name.
    color : tuple of int
        RGB colour.
    width : float or None
        Line width in UI points (None: Rerun's default).
    """

    path: str
    source: str
    column: int | None
    label: str
    color: tuple[int, int, int]
    width: float | None = None


def series(joints: tuple[str, ...], measured: bool = False,
           signals: tuple[str, ...] = ()) -> tuple[Series, ...]:
    """Every plotted series of an arm with ``joints`` (in the order of its columns), in
    the order `RerunRecorder.write` sends them; with ``measured`` (a run with a sensor
    fault, `RunInfo.measured`) also the measured angle beside the true one, and a series
    per joint of each of the controller's ``signals`` (`RunInfo.signals`)."""
    rows: list[Series] = []
    for j, joint in enumerate(joints):
        color = _JOINT_COLORS[j % len(_JOINT_COLORS)]
        rows += [
            Series(f"plots/angle/{joint}/q", "q", j, f"{joint} q", _BLUE),
            Series(f"plots/angle/{joint}/q_ref", "q_ref", j, f"{joint} q_ref", _ORANGE),
            # Wider than the reference it tracks, which Rerun draws over it (the views
            # draw their series in path order): a controller that holds q̂ on q_ref
            # still shows q̂ as a green rim around it.
            *([Series(f"plots/angle/{joint}/q_measured", "q_measured", j,
                      f"{joint} q̂ measured", _GREEN, MEASURED_WIDTH)] if measured else []),
            Series(f"plots/error/{joint}", "e", j, f"{joint} e", color),
            Series(f"plots/torque/{joint}/commanded", "tau_cmd", j, f"{joint} τ cmd", _BLUE),
            Series(
                f"plots/torque/{joint}/applied", "tau_applied", j, f"{joint} τ applied", _ORANGE
            ),
            Series(f"plots/sliding_surface/{joint}", "s", j, f"{joint} s", color),
            Series(f"plots/fault/gain/{joint}", "fault_gain", j, f"{joint} ρ", color),
            Series(f"plots/fault/offset/{joint}", "fault_offset", j, f"{joint} T_off", color),
            Series(f"plots/disturbance/{joint}", "disturbance", j, f"{joint} ω", color),
            *(Series(f"plots/signal/{name}/{joint}", f"signal:{name}", j, f"{joint} {name}",
                     color) for name in signals),
        ]
    rows.append(Series("plots/lyapunov/V", "V", None, "V = ½ sᵀs", _PURPLE))
    return tuple(rows)

#: Vertical field of view of Rerun's 3D eye (the viewer's default, which a blueprint
#: cannot set), rad.
EYE_FOV_Y = math.radians(55.0)
#: Narrowest width/height ratio of the arm's view that `arm_eye` frames the arm in (the
#: default blueprint's is wider; a narrower window may cut the reach at the sides).
EYE_MIN_ASPECT = 1.0
#: Viewing direction for an arm whose joints do not share one axis: MuJoCo's default
#: free camera (azimuth 90°, elevation −45°), from −y and above.
_OBLIQUE = np.array([0.0, 1.0, -1.0]) / math.sqrt(2.0)
#: Height of a fault window's step in its lane: entry i is i while off, i + this while on.
FAULT_LANE_STEP = 0.8


@dataclass(frozen=True)
class Eye:
    """A fixed eye of the 3D view.

    Attributes
    ----------
    position, look_target, eye_up : ndarray
        World coordinates of the eye, the point it looks at (and orbits), and its up axis.
    radius : float
        Radius of the sphere about ``look_target`` that the field of view holds: every
        point the arm can reach.
    """

    position: np.ndarray
    look_target: np.ndarray
    eye_up: np.ndarray
    radius: float

    @property
    def forward(self) -> np.ndarray:
        """Unit vector from the eye to its target."""
        ahead = self.look_target - self.position
        return ahead / np.linalg.norm(ahead)

    def controls(self) -> rrb.EyeControls3D:
        """The eye as blueprint controls of a `rrb.Spatial3DView`."""
        return rrb.EyeControls3D(
            position=self.position, look_target=self.look_target, eye_up=self.eye_up
        )


def _reach(model: mujoco.MjModel, data: mujoco.MjData, centre: np.ndarray) -> float:
    """Bound on the distance from ``centre`` of any geom or site over every pose of an
    arm of hinge joints: each body frame can be no further from its parent's than its
    offset plus twice its joints' offsets from its origin (a turn about an anchor)."""
    frame = np.zeros(model.nbody)
    for b in range(1, model.nbody):  # MuJoCo orders parents before their children
        parent = int(model.body_parentid[b])
        joints = model.jnt_pos[model.body_jntadr[b]:model.body_jntadr[b] + model.body_jntnum[b]]
        start = (np.linalg.norm(data.xpos[b] - centre) if parent == 0
                 else frame[parent] + np.linalg.norm(model.body_pos[b]))
        frame[b] = start + 2.0 * np.linalg.norm(joints, axis=1).sum()
    geoms = [
        model.geom_rbound[g] + (
            frame[body] + np.linalg.norm(model.geom_pos[g]) if body
            else np.linalg.norm(data.geom_xpos[g] - centre)  # the world's geoms stay put
        )
        for g, body in enumerate(model.geom_bodyid)
    ]
    sites = [
        frame[model.site_bodyid[s]] + np.linalg.norm(model.site_pos[s]) + model.site_size[s][0]
        for s in range(model.nsite)
    ]
    if not geoms and not sites:
        # Nothing drawn: MuJoCo's own extent (its box of the bodies, the world origin
        # included, at qpos0). Too wide for an arm away from the origin, so only then.
        return float(np.linalg.norm(model.stat.center - centre) + 0.5 * model.stat.extent)
    return float(max(geoms + sites))


def arm_eye(model: mujoco.MjModel) -> Eye:
    """Where the 3D view looks from: fixed for the whole run, framing all the arm can reach.

    The eye looks at the base of the arm (the mean anchor of the joints of the bodies on
    the world body; `mujoco.MjModel.stat.center` for a model without joints) and keeps
    the sphere of `_reach` about it in view. A planar arm, whose hinges all turn about
    one axis, is seen along that axis (from above when it is vertical, else from −y,
    else from −x), so that it moves in the image plane; any other arm from `_OBLIQUE`.
    The distance fits the sphere in the narrower half-angle of `EYE_FOV_Y` at
    `EYE_MIN_ASPECT`. Up is the world's +z (+y when looking along z).

    Parameters
    ----------
    model : mujoco.MjModel
        The compiled model (its ``qpos0`` pose).

    Returns
    -------
    Eye
    """
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    roots = [b for b in range(1, model.nbody)
             if model.body_parentid[b] == 0 and model.body_jntnum[b] > 0]
    centre = (np.mean([data.xanchor[model.body_jntadr[b]] for b in roots], axis=0) if roots
              else np.array(model.stat.center, dtype=float))
    axes = data.xaxis[: model.njnt]
    hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
    planar = model.njnt > 0 and all(int(k) == hinge for k in model.jnt_type) and bool(
        np.all(np.linalg.norm(np.cross(axes, axes[0]), axis=1) < 1e-9)
    )
    forward = _OBLIQUE
    if planar:
        axis = axes[0] / np.linalg.norm(axes[0])
        # From above, else from -y, else from -x: the first component clearly nonzero.
        for k, sign in ((2, -1.0), (1, 1.0), (0, 1.0)):
            if abs(axis[k]) > 1e-9:
                forward = axis if sign * axis[k] > 0 else -axis
                break
    up = np.array([0.0, 0.0, 1.0]) - forward[2] * forward
    if np.linalg.norm(up) < 1e-6:  # looking along z
        up = np.array([0.0, 1.0, 0.0]) - forward[1] * forward
    radius = _reach(model, data, centre)
    half = math.atan(math.tan(EYE_FOV_Y / 2) * min(1.0, EYE_MIN_ASPECT))
    distance = radius / math.sin(half)
    return Eye(
        position=centre - distance * forward,
        look_target=centre,
        eye_up=up / np.linalg.norm(up),
        radius=radius,
    )


def _plots(*views: tuple[str, str]) -> rrb.Horizontal:
    """One row of time-series views: (origin, title) each."""
    return rrb.Horizontal(*(rrb.TimeSeriesView(origin=o, name=n) for o, n in views))


#: Most joints in one tab of per-joint views: as three plots side by side, or three
#: rows, each plot still has room for its axes in a 1400 × 850 px window.
JOINTS_PER_TAB = 3


def _joint_tabs(name: str, joints: tuple[str, ...],
                tab: Callable[[tuple[str, ...], str], rrb.Vertical]) -> list[rrb.Vertical]:
    """``tab(group, title)`` for each group of `JOINTS_PER_TAB` joints; the title is
    ``name``, with the group's joints (``joint4–joint6``) when there is more than one."""
    groups = [joints[k:k + JOINTS_PER_TAB] for k in range(0, len(joints), JOINTS_PER_TAB)]
    return [tab(group, name if len(groups) == 1 else
                f"{name} {'–'.join(dict.fromkeys((group[0], group[-1])))}")
            for group in groups]


def default_blueprint(model: mujoco.MjModel, signals: tuple[str, ...] = ()) -> rrb.Blueprint:
    """The layout every recording is sent with.

    Left: the arm in 3D, seen from `arm_eye`, above tabs with the run's documents.
    Right: tabs of time series, at most three rows each: tracking (angles, errors,
    torques; a view per joint in each row), all joints (the tracking errors and the
    sliding surfaces, a view each with a series per joint, and V; a view per
    controller signal of ``signals``), with ``diagnosis:`` the diagnosis (residuals and
    alarms, ρ̂ and T̂_off, a series per joint each), the faults
    (windows and events), and a row per joint of the actuator gain and offset written
    and the disturbance. Tracking and actuators take `JOINTS_PER_TAB` joints a tab
    (one tab each for the paper's arm). Rerun's blueprint,
    selection and time panels start collapsed (the time panel to its play bar), so the
    views have the window.
    """
    joints = joint_names(model)
    tracking = _joint_tabs("tracking", joints, lambda group, title: rrb.Vertical(
        _plots(*((f"plots/angle/{j}", f"{j}: angle q vs q_ref (rad)") for j in group)),
        _plots(*((f"plots/error/{j}", f"{j}: tracking error e (rad)") for j in group)),
        _plots(*((f"plots/torque/{j}", f"{j}: torque cmd vs applied (N·m)") for j in group)),
        name=title,
    ))
    # One view per quantity, a series per joint: the whole arm at a glance.
    every_joint = rrb.Vertical(
        _plots(("plots/error", "tracking error e, every joint (rad)")),
        _plots(("plots/sliding_surface", "sliding surface s, every joint")),
        _plots(("plots/lyapunov", "Lyapunov V = ½ sᵀs")),
        *(_plots((f"plots/signal/{name}", f"controller signal {name}, every joint"))
          for name in signals if name not in DIAGNOSIS_SIGNALS),
        name="all joints",
    )
    # A run with ``diagnosis:``: its residuals, alarms and estimates, a series per joint,
    # over the true fault windows.
    diagnosis = [rrb.Vertical(
        _plots(("plots/signal/residual", "residual r, every joint (N·m)"),
               ("plots/signal/alarm", "alarm (0/1), every joint")),
        _plots(("plots/signal/rho_hat", "estimate ρ̂, every joint"),
               ("plots/signal/offset_hat", "estimate T̂_off, every joint (N·m)")),
        _plots((FAULT_ACTIVE, "true fault windows (lane i: entry i)")),
        name="diagnosis",
    )] if set(DIAGNOSIS_SIGNALS) <= set(signals) else []
    faults = rrb.Vertical(
        _plots((FAULT_ACTIVE, "fault windows (lane i: entry i)")),
        rrb.TextLogView(origin="run/events", name="events"),
        name="faults",
    )
    # A view per joint: two joints under one fault share its values, and one line
    # would hide the other.
    actuators = _joint_tabs("actuators", joints, lambda group, title: rrb.Vertical(
        *(_plots((f"plots/fault/gain/{j}", f"{j}: actuator gain ρ"),
                 (f"plots/fault/offset/{j}", f"{j}: offset T_off (N·m)"),
                 (f"plots/disturbance/{j}", f"{j}: disturbance ω (N·m)"))
          for j in group),
        name=title,
    ))
    documents = rrb.Tabs(
        rrb.TextDocumentView(origin="run/status", name="status"),
        rrb.TextDocumentView(origin="run/metrics", name="metrics"),
        rrb.TextDocumentView(origin="run/scenario", name="scenario"),
    )
    arm = rrb.Spatial3DView(origin="world", name="arm", eye_controls=arm_eye(model).controls())
    left = rrb.Vertical(arm, documents, row_shares=[3, 2])
    return rrb.Blueprint(
        rrb.Horizontal(left, rrb.Tabs(*tracking, every_joint, *diagnosis, faults, *actuators),
                       column_shares=[2, 3]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
    )


def recording_id(scenario_name: str, seed: int) -> str:
    """Recording id of a run: a UUID5 of scenario name and seed, so that every
    recording of one run (live, replayed, replayed again) lands in the same recording."""
    return str(uuid.uuid5(_RECORDING_NAMESPACE, f"{scenario_name}\0{seed}"))


def _sim_time(t: np.ndarray) -> rr.TimeColumn:
    # Rounded like the MCAP log_time; TimeColumn itself would truncate float seconds.
    return rr.TimeColumn(TIMELINE, duration=log_time_ns(t).astype("timedelta64[ns]"))


def _xyzw(quat_wxyz: np.ndarray) -> np.ndarray:
    """MuJoCo quaternions are w, x, y, z; Rerun's are x, y, z, w (last axis)."""
    return quat_wxyz[..., [1, 2, 3, 0]]


def _capsule(size: np.ndarray, pos: np.ndarray, quat: np.ndarray, **style: Any) -> Any:
    radius, half = size[0], size[1]
    axis = np.empty(3)
    mujoco.mju_rotVecQuat(axis, np.array([0.0, 0.0, 1.0]), quat)
    # Rerun's capsule runs from its translation along +z; MuJoCo's is centred.
    return rr.Capsules3D(
        lengths=[2 * half],
        radii=[radius],
        translations=[pos - half * axis],
        quaternions=[_xyzw(quat)],
        **style,
    )


def _cylinder(size: np.ndarray, pos: np.ndarray, quat: np.ndarray, **style: Any) -> Any:
    return rr.Cylinders3D(
        lengths=[2 * size[1]], radii=[size[0]], centers=[pos], quaternions=[_xyzw(quat)], **style
    )


def _sphere(size: np.ndarray, pos: np.ndarray, quat: np.ndarray, **style: Any) -> Any:
    return rr.Ellipsoids3D(
        half_sizes=[np.full(3, size[0])], centers=[pos], quaternions=[_xyzw(quat)], **style
    )


def _ellipsoid(size: np.ndarray, pos: np.ndarray, quat: np.ndarray, **style: Any) -> Any:
    return rr.Ellipsoids3D(half_sizes=[size], centers=[pos], quaternions=[_xyzw(quat)], **style)


def _box(size: np.ndarray, pos: np.ndarray, quat: np.ndarray, **style: Any) -> Any:
    return rr.Boxes3D(half_sizes=[size], centers=[pos], quaternions=[_xyzw(quat)], **style)


#: MuJoCo geom type -> Rerun archetype builder of a primitive geom. Meshes are
#: `body_meshes`; planes and height fields are not drawn (an arm has none).
_GEOM_BUILDERS: dict[int, Callable[..., Any]] = {
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): _capsule,
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): _cylinder,
    int(mujoco.mjtGeom.mjGEOM_SPHERE): _sphere,
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): _ellipsoid,
    int(mujoco.mjtGeom.mjGEOM_BOX): _box,
}


def _part(name: str) -> str:
    return rr.escape_entity_path_part(name)


def _frame_path(model: mujoco.MjModel, body_id: int) -> str:
    """Entity of a body frame: ``world/base`` for the world body; a body under its
    parent's entity, the world's children under ``world/arm`` (``world/arm/link1/link2``)."""
    if body_id == 0:
        return "world/base"
    parent = int(model.body_parentid[body_id])
    above = "world/arm" if parent == 0 else _frame_path(model, parent)
    return f"{above}/{_part(link_name(model, body_id))}"


def _site_path(model: mujoco.MjModel, site_id: int) -> str:
    """Entity of a site frame: under its body's entity."""
    body = _frame_path(model, int(model.site_bodyid[site_id]))
    return f"{body}/{_part(site_name(model, site_id))}"


def _geometry(model: mujoco.MjModel) -> dict[str, list[Any]]:
    """Static archetypes of the model, by entity: one per drawable geom in its body's
    frame (a mesh geom's `Mesh3D` placed by its `InstancePoses3D`), and a point marker
    per site."""
    out: dict[str, list[Any]] = {}
    for g in range(model.ngeom):
        build = _GEOM_BUILDERS.get(int(model.geom_type[g]))
        if build is None:
            continue
        path = f"{_frame_path(model, int(model.geom_bodyid[g]))}/{_part(geom_name(model, g))}"
        out[path] = [build(
            model.geom_size[g],
            model.geom_pos[g],
            model.geom_quat[g],
            colors=[geom_rgba(model, g)],
            fill_mode=rr.components.FillMode.Solid,
        )]
    for b in range(model.nbody):
        for mesh in body_meshes(model, b):
            out[f"{_frame_path(model, b)}/{_part(mesh.name)}"] = [
                rr.Mesh3D(vertex_positions=mesh.vertices, triangle_indices=mesh.faces,
                          vertex_normals=mesh.normals, albedo_factor=mesh.rgba),
                rr.InstancePoses3D(translations=[mesh.pos], quaternions=[_xyzw(mesh.quat)]),
            ]
    for s in range(model.nsite):
        out[_site_path(model, s)] = [rr.Points3D(
            [[0.0, 0.0, 0.0]], radii=[model.site_size[s][0]], colors=[model.site_rgba[s]]
        )]
    return out


class _FramePoses(FramePoses):
    """`FramePoses` with Rerun entity paths and x, y, z, w quaternions."""

    def __init__(self, model: mujoco.MjModel) -> None:
        super().__init__(model)
        self.paths = [_frame_path(model, b) for b in range(1, model.nbody)]
        self.paths += [_site_path(model, s) for s in range(model.nsite)]

    def __call__(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each frame's pose in its parent entity's: the entities nest as the URDF's
        links, so Rerun composes them (no forward kinematics here)."""
        pos, quat = self.local(q)
        return pos, _xyzw(quat)


#: Unit of each metric (docs/metrics.md) in the metrics panel; blank: a share or count.
METRIC_UNITS: dict[str, str] = {
    "max_abs_error": "rad",
    "max_steady_error": "rad",
    "rmse": "rad",
    "iae": "rad·s",
    "itae": "rad·s²",
    "tv_per_s": "N·m/s",
    "control_energy": "N²·m²·s",
    "peak_torque": "N·m",
    "band_entry_time": "s",
    "settling_time": "s",
    "time_at_limit": "s",
    "measured_max_abs_error": "rad",
    "measured_max_steady_error": "rad",
    "measured_rmse": "rad",
}


def _markdown_table(header: tuple[str, ...], rows: list[tuple[str, ...]]) -> str:
    def cell(text: str) -> str:
        return text.replace("|", "\\|")  # a bare | would end the cell

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _markdown(text: str) -> rr.TextDocument:
    return rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN)


def _code_block(text: str, language: str) -> rr.TextDocument:
    """``text`` verbatim in a fenced (monospace) block, its fence longer than any run of
    backticks inside."""
    fence = "`" * max(3, 1 + max((len(r) for r in re.findall("`+", text)), default=0))
    body = text.rstrip("\n")
    return _markdown(f"{fence}{language}\n{body}\n{fence}\n")


def _metrics_markdown(metrics: Mapping[str, Any], joints: tuple[str, ...]) -> rr.TextDocument:
    """One table with a column per joint of ``joints`` that has metrics, then one table per
    other group (``run``)."""
    joints = tuple(j for j in joints if isinstance(metrics.get(j), Mapping))
    keys = dict.fromkeys(k for j in joints for k in metrics[j])
    parts = [_markdown_table(
        ("metric", "unit", *joints),
        [(k, METRIC_UNITS.get(k, ""), *(format_value(metrics[j].get(k)) for j in joints))
         for k in keys],
    )]
    for group, values in metrics.items():
        if group not in joints and isinstance(values, Mapping):
            rows = [(k, METRIC_UNITS.get(k, ""), format_value(v)) for k, v in values.items()
                    if not isinstance(v, Mapping)]
            parts.append(f"## {group}\n\n" + _markdown_table(("metric", "unit", "value"), rows))
            # A group's entries (the diagnosis' faults): a row each, a column per score.
            entries = {k: v for k, v in values.items() if isinstance(v, Mapping)}
            columns = dict.fromkeys(c for v in entries.values() for c in v)
            if entries:
                parts.append(_markdown_table(
                    ("entry", *columns),
                    [(k, *(format_value(v.get(c)) for c in columns)) for k, v in entries.items()]))
    return _markdown("\n".join(parts))


def _status_markdown(
    status: str, rows: Mapping[str, str], metadata: Mapping[str, str]
) -> rr.TextDocument:
    """``# status``, then the ``rows`` describing the run, then its metadata (each value
    in a code span, ``—`` for an empty one)."""
    parts = [f"# {status}\n", _markdown_table(("field", "value"), list(rows.items()))]
    if metadata:
        table = [(k, f"`{v}`" if v else "—") for k, v in metadata.items()]
        parts.append("## run\n\n" + _markdown_table(("key", "value"), table))
    return _markdown("\n".join(parts))


class RerunRecorder:
    """`Recorder` that sends a run to Rerun: an ``.rrd`` file, a viewer, a gRPC server.

    One `rerun.RecordingStream` per run (never the global recording), with application
    id ``application_id`` and recording id `recording_id` (scenario name, seed). At
    least one of ``rrd_path``, ``connect``, ``serve`` must be given; any combination
    works.

    Parameters
    ----------
    rrd_path : Path, optional
        Save to this ``.rrd``. The recording is written to ``rrd_path`` + ``.part``
        and renamed in `finish` (replacing an existing file); `abort` deletes it, as
        does `finish` when the file cannot be written (an `OSError`).
    connect : str, optional
        Stream live to the gRPC server of a viewer (or ``rerun --serve-grpc``),
        e.g. ``rerun+http://127.0.0.1:9876/proxy``. An unreachable viewer costs a
        warning in `finish`, never the run or the file.
    serve : bool, default False
        Host a gRPC server (all interfaces) that viewers connect to at `serve_uri`.
        It buffers the whole run and stays up after `finish` until `close` or
        `serve_until_interrupted`.
    serve_port : int, default 9876
        Port of that server.
    application_id : str, default "fsmc_mj"
        Rerun application id (the viewer groups recordings and blueprints by it).
    batch : int, optional
        Samples per send. Default: each block `write` gets when streaming
        (``connect``/``serve``), `FILE_BATCH` when only saving.

    Attributes
    ----------
    serve_uri : str or None
        URL viewers connect to (``rerun URL``), set by `start` when serving.
    """

    def __init__(
        self,
        *,
        rrd_path: Path | Callable[[], Path] | None = None,
        connect: str | None = None,
        serve: bool = False,
        serve_port: int = DEFAULT_GRPC_PORT,
        application_id: str = "fsmc_mj",
        batch: int | None = None,
    ) -> None:
        if rrd_path is None and connect is None and not serve:
            raise ValueError("RerunRecorder needs rrd_path, connect or serve")
        if batch is not None and batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        live = connect is not None or serve
        self.batch = batch if batch is not None else (1 if live else FILE_BATCH)
        # A callable is resolved in `start`, e.g. to name the .rrd after the MCAP log
        # that a recorder started just before names itself.
        self._rrd_source = rrd_path
        self.rrd_path = None if rrd_path is None or callable(rrd_path) else Path(rrd_path)
        self.connect = connect
        self.serve = serve
        self.serve_port = serve_port
        self.application_id = application_id
        self.serve_uri: str | None = None
        self._rec: rr.RecordingStream | None = None
        self._written = 0

    @property
    def part_path(self) -> Path | None:
        """Where the ``.rrd`` is written until `finish` renames it to `rrd_path`."""
        return (
            None if self.rrd_path is None else self.rrd_path.with_name(self.rrd_path.name + PART)
        )

    def start(self, info: RunInfo) -> None:
        """Open the sinks with the default blueprint and log the static content: view
        coordinates, the arm's geometry and site markers, series styles, the scenario
        and a ``running`` status."""
        if self._rec is not None:
            raise RuntimeError("RerunRecorder.start called twice")
        if callable(self._rrd_source):
            self.rrd_path = Path(self._rrd_source())
        self._poses = _FramePoses(info.model)
        self._joints = joint_names(info.model)
        self._series = series(self._joints, info.measured, info.signals)
        geometry = _geometry(info.model)
        rec = rr.RecordingStream(
            self.application_id, recording_id=recording_id(info.scenario_name, info.seed)
        )
        if not rec.is_enabled():
            raise RuntimeError("Rerun logging is disabled (environment variable RERUN=off)")
        self._rec, self._written, self._metadata = rec, 0, dict(info.metadata)
        self._span = (0.0, 0.0)  # the first and last sample times sent
        self._identity = {"scenario": info.scenario_name, "seed": str(info.seed)}
        self._pending, self._faults = Pending(len(info.fault_labels)), info.fault_labels
        self._last_active = np.zeros(len(info.fault_labels), dtype=bool)
        try:
            rec.set_sinks(*self._sinks(), default_blueprint=default_blueprint(info.model,
                                                                               info.signals))
            rec.send_recording_name(f"{info.scenario_name} (seed {info.seed})")
            rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
            for path, archetypes in geometry.items():
                rec.log(path, *archetypes, static=True)
            for line in self._series:
                rec.log(line.path, rr.SeriesLines(names=line.label, colors=line.color,
                                                  widths=line.width), static=True)
            for i, label in enumerate(self._faults):
                color = _FAULT_COLORS[i % len(_FAULT_COLORS)]
                rec.log(f"{FAULT_ACTIVE}/{i}", rr.SeriesLines(names=label, colors=color),
                        static=True)
            rec.log("run/scenario", _code_block(info.resolved_yaml, "yaml"), static=True)
            if info.scenario_text is not None:
                rec.log("run/scenario_file", _code_block(info.scenario_text, "yaml"), static=True)
            rec.log("run/status", _status_markdown("running", self._identity, self._metadata),
                    static=True)
        except BaseException:
            self.abort()
            raise

    def _sinks(self) -> list[Any]:
        sinks: list[Any] = []
        if self.part_path is not None:
            self.part_path.parent.mkdir(parents=True, exist_ok=True)
            # Created here, where a full or read-only disk is an OSError: Rerun's own
            # writer (which replaces it) only logs its errors.
            start_part(self.part_path)
            sinks.append(rr.FileSink(self.part_path))
        if self.connect is not None:
            sinks.append(rr.GrpcSink(self.connect))
        if self.serve:
            # Newer rerun-sdk names the server sink RelayServerSink (GrpcServerSink is its
            # deprecated alias there, the only name in older releases).
            server_sink = getattr(rr, "RelayServerSink", None) or rr.GrpcServerSink
            server = server_sink(port=self.serve_port)
            self.serve_uri = server.uri
            sinks.append(server)
        return sinks

    def write(self, chunk: RunResult) -> None:
        """Take the samples of ``chunk``; send them once `batch` samples have come."""
        self._require_stream()
        self._pending.add(chunk)
        if self._pending.count >= self.batch:
            self._send()

    def _send(self) -> None:
        """Send every series, fault window and frame pose of the samples taken: one
        ``send_columns`` each; a fault's onset and end also as ``run/events``."""
        rec = self._require_stream()
        chunk = self._pending.take()
        if chunk is None:
            return
        times = [_sim_time(chunk.t)]
        # A diverging run may overflow to inf: that is the honest value of V.
        with np.errstate(over="ignore", invalid="ignore"):
            v = 0.5 * (chunk.s * chunk.s).sum(axis=1)
        sources = {**chunk.arrays(), "V": v,
                   **{f"signal:{name}": values for name, values in chunk.signals.items()}}
        for line in self._series:
            values = sources[line.source]
            if line.column is not None:
                values = values[:, line.column]
            rec.send_columns(line.path, indexes=times, columns=rr.Scalars.columns(scalars=values))
        self._send_faults(rec, chunk)
        pos, quat = self._poses(chunk.q)
        for i, path in enumerate(self._poses.paths):
            rec.send_columns(
                path,
                indexes=times,
                columns=rr.Transform3D.columns(translation=pos[:, i], quaternion=quat[:, i]),
            )
        if len(chunk):
            self._span = (self._span[0] if self._written else float(chunk.t[0]),
                          float(chunk.t[-1]))
        self._written += len(chunk)

    def _send_faults(self, rec: rr.RecordingStream, chunk: RunResult) -> None:
        active = chunk.fault_active
        times = [_sim_time(chunk.t)]
        for i in range(active.shape[1]):
            lane = i + FAULT_LANE_STEP * active[:, i]  # own lane: windows never overlap
            rec.send_columns(f"{FAULT_ACTIVE}/{i}", indexes=times,
                             columns=rr.Scalars.columns(scalars=lane))
        # Onsets and ends, the previous block's last sample included.
        changed = np.diff(np.vstack((self._last_active, active)).astype(np.int8), axis=0)
        rows, entries = np.nonzero(changed)
        if len(rows):
            text = [f"fault {'on' if changed[k, i] > 0 else 'off'}: {self._faults[i]}"
                    for k, i in zip(rows, entries, strict=True)]
            rec.send_columns(
                "run/events",
                indexes=[_sim_time(chunk.t[rows])],
                columns=rr.TextLog.columns(text=text, level=["INFO"] * len(text)),
            )
        self._last_active = active[-1].copy()

    def finish(self, result: RunResult) -> None:
        """Send samples of ``result`` not yet written, the status, metrics and (for a run
        that did not end ``ok``) an event; flush, rename the ``.part`` to `rrd_path` and
        close the stream, unless serving.

        Raises
        ------
        OSError
            If the file sink failed (full disk, vanished folder); the ``.part`` is
            deleted, no ``.rrd`` is written.
        """
        rec = self._require_stream()
        self._pending.add_rest(result, self._written)
        self._send()
        self._log_outcome(rec, result)
        try:
            rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except RuntimeError as exc:
            if self._file_failed(exc):
                # A full disk or a vanished folder: the .part is cut off, never an .rrd.
                # The stream is dropped, not disconnected: Rerun's disconnect can wait
                # for its failed file writer forever.
                self._rec = None
                if self.part_path is not None:
                    self.part_path.unlink(missing_ok=True)
                raise OSError(errno.EIO, f"Rerun could not write the recording ({exc})",
                              str(self.rrd_path)) from None
            # A viewer that cannot be reached (or went away): the file sink has every row.
            warnings.warn(f"Rerun: {exc}", RuntimeWarning, stacklevel=2)
        if self.serve:
            # Writes the footer and closes the file only: the server stays up for viewers.
            rerun_bindings.finalize_deferred_sinks(recording=rec.to_native())
        else:
            self.close()
        if self.part_path is not None:
            try:
                if not _has_footer(self.part_path):
                    # Rerun only logs a failed last write (the footer, at close).
                    raise OSError(errno.EIO, "Rerun could not write the recording (it has "
                                  "no footer)", str(self.rrd_path))
                commit_path(self.part_path, self.rrd_path)  # fsync, rename, fsync the dir
            except BaseException:
                self.part_path.unlink(missing_ok=True)  # as abort: no partial .rrd
                raise

    def _file_failed(self, exc: RuntimeError) -> bool:
        """Whether a flush error is the file sink's: any error when the file is the only
        sink, else Rerun's message for its file writer stopping."""
        if self.part_path is None:
            return False
        return (self.connect is None and not self.serve) or FILE_WRITER_FAILED in str(exc)

    def _log_outcome(self, rec: rr.RecordingStream, result: RunResult) -> None:
        # What was sent: `simulate(keep=False)` finishes with a result of no samples.
        duration = self._span[1] - self._span[0] if self._written else 0.0
        rows = {
            **self._identity,
            "status time": "—" if result.status_time is None else f"{result.status_time:.4g} s",
            "status reason": result.status_reason or "—",
            "samples": str(self._written),
            "duration": f"{duration:.4g} s",
        }
        rec.log("run/status", _status_markdown(result.status, rows, self._metadata), static=True)
        rec.log("run/metrics", _metrics_markdown(result.metrics, self._joints), static=True)
        if result.status != "ok" and result.status_time is not None:
            rec.send_columns(
                "run/events",
                indexes=[_sim_time(np.array([result.status_time]))],
                columns=rr.TextLog.columns(
                    text=[f"{result.status}: {result.status_reason}"], level=["WARN"]
                ),
            )

    def abort(self) -> None:
        """Close the stream and delete the ``.part``: a partial ``.rrd`` is of no use, the
        MCAP log is the crash-safe record."""
        if self._rec is None:
            return
        try:
            self.close()
        finally:
            if self.part_path is not None:
                self.part_path.unlink(missing_ok=True)

    def close(self) -> None:
        """Close every sink (and stop the gRPC server). Idempotent."""
        if self._rec is not None:
            rec, self._rec = self._rec, None
            rec.disconnect()

    def serve_until_interrupted(self) -> None:
        """Keep the gRPC server up for viewers until Ctrl-C, then `close`."""
        if self._rec is None or not self.serve:
            raise RuntimeError("RerunRecorder is not serving")
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            pass
        finally:
            self.close()

    def _require_stream(self) -> rr.RecordingStream:
        if self._rec is None:
            raise RuntimeError("RerunRecorder is not started (or already finished)")
        return self._rec


def _has_footer(path: Path) -> bool:
    """Whether the ``.rrd`` at ``path`` ends with Rerun's footer (written last, at close)."""
    with path.open("rb") as f:
        f.seek(max(path.stat().st_size - 64, 0))
        return RRD_FOOTER_MAGIC in f.read()


def check_viewer(url: str, option: str, timeout: float = PROBE_TIMEOUT_S) -> None:
    """Check, before a run, that ``url`` is a viewer URL that something listens at.

    Rerun parses the URL (``rr.GrpcSink``); the probe is a TCP connection to its host
    and port. A gRPC sink never fails: it retries, then gives up silently at the end
    of the run, so without the probe an unreachable viewer costs the flush timeout
    and delivers nothing.

    Parameters
    ----------
    url : str
        e.g. ``rerun+http://127.0.0.1:9876/proxy``.
    option : str
        The option that gave ``url``, named in the error.
    timeout : float
        Longest wait for the connection, s.

    Raises
    ------
    UserError
        A URL Rerun does not accept, or nothing accepting connections at it.
    """
    try:
        rr.GrpcSink(url)
    except (RuntimeError, ValueError) as exc:
        reason = str(exc).split('": ', 1)[-1]  # Rerun's message repeats the URL first
        raise UserError(f"{option} {url!r}: not a Rerun gRPC URL ({reason})") from None
    parts = urlsplit(url)
    port = parts.port or _DEFAULT_PORTS.get(parts.scheme, DEFAULT_GRPC_PORT)
    try:
        socket.create_connection((parts.hostname, port), timeout=timeout).close()
    except OSError as exc:
        reason = "timed out" if isinstance(exc, TimeoutError) else exc.strerror or str(exc)
        raise UserError(f"{option} {url!r}: no Rerun viewer reachable at "
                        f"{parts.hostname}:{port} ({reason})") from None


def replay(
    log_path: Path,
    *,
    rrd_path: Path | None = None,
    connect: str | None = None,
    serve: bool = False,
) -> None:
    """Send an MCAP log written by `McapRecorder` to Rerun, as the live run did.

    The run and what describes it come from `fsmc_mj.recorders.mcap_log.run_info`: the
    run from `load_log`, scenario and MJCF from the log's attachments (the MJCF is
    compiled for the geometry), name and seed from its run record, so the recording has
    the live run's entities, blueprint and recording id. Samples are written in blocks
    of `fsmc_mj.core.period.CHUNK`.

    Parameters
    ----------
    log_path : Path
        A finished ``.mcap`` log (`recover` a ``.part`` first).
    rrd_path, connect, serve
        As for `RerunRecorder`. With ``serve`` the call blocks, serving on port
        `DEFAULT_GRPC_PORT`, until Ctrl-C.

    Raises
    ------
    UserError
        If ``log_path`` is not a finished fsmc-mj log (`log_summary`), or its MJCF
        attachment or seed is missing or unreadable.
    """
    log_path = Path(log_path)
    info, result = run_info(log_path)
    recorder = RerunRecorder(rrd_path=rrd_path, connect=connect, serve=serve)
    recorder.start(info)
    try:
        for start in range(0, len(result), CHUNK):
            recorder.write(result.window(start, start + CHUNK))
    except BaseException:
        recorder.abort()
        raise
    recorder.finish(result)
    if serve:
        print(
            f"Serving {log_path.name} at {recorder.serve_uri} (open it with "
            f"`rerun {recorder.serve_uri}`); Ctrl-C to stop.",
            file=sys.stderr,
        )
        recorder.serve_until_interrupted()
