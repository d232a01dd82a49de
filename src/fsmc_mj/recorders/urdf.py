"""URDF, visual primitives and meshes generated from a compiled MuJoCo model.

Viewers that know nothing of MJCF (Rerun's MCAP ``urdf`` decoder, Foxglove's URDF
layer) draw the arm from the URDF that `urdf_from_model` builds; the MCAP ``/scene``
channel draws the same `Primitive` shapes and, embedded, the `Mesh` of each mesh geom
(the URDF has no way to carry mesh data itself). Link frames are MuJoCo body frames,
and ``/tf`` moves them the way ROS does: each link in its URDF parent's frame.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import mujoco
import numpy as np

#: Name of the URDF root link: the world body, parent of ``link1``.
WORLD_FRAME = "world"

# Plain ints: MuJoCo's enums do not compare equal to numpy ints inside `in` or dict keys.
_CAPSULE, _CYLINDER, _SPHERE, _BOX, _ELLIPSOID, _MESH = (
    int(g)
    for g in (
        mujoco.mjtGeom.mjGEOM_CAPSULE,
        mujoco.mjtGeom.mjGEOM_CYLINDER,
        mujoco.mjtGeom.mjGEOM_SPHERE,
        mujoco.mjtGeom.mjGEOM_BOX,
        mujoco.mjtGeom.mjGEOM_ELLIPSOID,
        mujoco.mjtGeom.mjGEOM_MESH,
    )
)
_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
_URDF_JOINT_TYPES = {
    int(mujoco.mjtJoint.mjJNT_HINGE): "revolute",
    int(mujoco.mjtJoint.mjJNT_SLIDE): "prismatic",
}


@dataclass(frozen=True)
class Primitive:
    """A solid in its body's frame.

    Attributes
    ----------
    kind : str
        ``"cylinder"`` (axis along local z), ``"sphere"`` or ``"box"``.
    pos : ndarray, shape (3,)
        Centre in the body frame, m.
    quat : ndarray, shape (4,)
        Orientation in the body frame, MuJoCo order ``w, x, y, z``.
    size : ndarray, shape (3,)
        Full extents along local x, y, z, m (diameter, diameter, length for a cylinder).
    rgba : ndarray, shape (4,)
        Colour, components in [0, 1].
    """

    kind: str
    pos: np.ndarray
    quat: np.ndarray
    size: np.ndarray
    rgba: np.ndarray


@dataclass(frozen=True)
class Mesh:
    """The triangle mesh of one mesh geom, in the geom's frame: MuJoCo's compiled mesh
    (scaled and re-centred by the compiler, as the simulation uses it).

    Attributes
    ----------
    name : str
        The geom's name, ``geom{id}`` when it has none.
    pos : ndarray, shape (3,)
        Origin of the geom frame in its body's frame, m.
    quat : ndarray, shape (4,)
        Orientation of the geom frame in its body's frame, ``w, x, y, z``.
    vertices : ndarray, shape (V, 3), float32
        Vertex positions in the geom frame, m.
    faces : ndarray, shape (F, 3), uint32
        Vertex indices of each triangle, counter-clockwise seen from outside.
    normals : ndarray, shape (V, 3), float32
        A unit normal per vertex.
    rgba : ndarray, shape (4,)
        Colour, components in [0, 1].
    """

    name: str
    pos: np.ndarray
    quat: np.ndarray
    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    rgba: np.ndarray


def link_name(model: mujoco.MjModel, body_id: int) -> str:
    """URDF link (and logged frame) of a body: `WORLD_FRAME` for the world body, else
    the body name, ``body{id}`` when it has none (URDF links need names)."""
    if body_id == 0:
        return WORLD_FRAME
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body_id) or f"body{body_id}"


def model_name(model: mujoco.MjModel) -> str:
    """The model's name (``<mujoco model="...">``), empty when it has none."""
    return bytes(model.names).split(b"\0", 1)[0].decode()


def site_name(model: mujoco.MjModel, site_id: int) -> str:
    """Name of a site, ``site{id}`` when it has none."""
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, site_id) or f"site{site_id}"


def geom_name(model: mujoco.MjModel, geom_id: int) -> str:
    """Name of a geom, ``geom{id}`` when it has none."""
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, geom_id) or f"geom{geom_id}"


def geom_rgba(model: mujoco.MjModel, geom_id: int) -> np.ndarray:
    """Colour of a geom as MuJoCo draws it: its material's, else its own ``rgba``."""
    matid = model.geom_matid[geom_id]
    return (model.mat_rgba[matid] if matid >= 0 else model.geom_rgba[geom_id]).copy()


def body_primitives(model: mujoco.MjModel, body_id: int) -> list[Primitive]:
    """Visual primitives of the geoms of one body.

    A capsule becomes a cylinder plus a sphere at each end (neither URDF nor Foxglove
    has capsules). Meshes are `body_meshes`; planes and height fields are skipped:
    an arm has none moving with a link.
    """
    shapes: list[Primitive] = []
    for g in np.flatnonzero(model.geom_bodyid == body_id):
        gtype, size = int(model.geom_type[g]), model.geom_size[g]
        pos, quat = model.geom_pos[g].copy(), model.geom_quat[g].copy()
        rgba = geom_rgba(model, g)
        if gtype in (_CAPSULE, _CYLINDER):
            radius, half = size[0], size[1]
            shapes.append(
                Primitive("cylinder", pos, quat, np.array([2 * radius, 2 * radius, 2 * half]), rgba)
            )
            if gtype == _CAPSULE:
                axis = _quat_to_mat(quat)[:, 2]
                ball = np.full(3, 2 * radius)
                for end in (pos - half * axis, pos + half * axis):
                    shapes.append(Primitive("sphere", end, quat, ball, rgba))
        elif gtype == _SPHERE:
            shapes.append(Primitive("sphere", pos, quat, np.full(3, 2 * size[0]), rgba))
        elif gtype in (_BOX, _ELLIPSOID):
            # An ellipsoid is drawn as its bounding box: good enough for a viewer.
            shapes.append(Primitive("box", pos, quat, 2 * size, rgba))
    return shapes


def body_meshes(model: mujoco.MjModel, body_id: int) -> list[Mesh]:
    """The `Mesh` of each mesh geom of one body, in geom id order.

    MuJoCo keeps normals apart from vertices (``mesh_facenormal`` indexes them per
    triangle corner); each vertex takes the normal of its corners, which is the one
    normal it has when the compiler computed them (``mesh_facenormal`` equal to
    ``mesh_face``, as for meshes loaded from STL files).
    """
    meshes: list[Mesh] = []
    for g in np.flatnonzero(model.geom_bodyid == body_id):
        m = int(model.geom_dataid[g])
        if int(model.geom_type[g]) != _MESH or m < 0:
            continue
        v0, nv = int(model.mesh_vertadr[m]), int(model.mesh_vertnum[m])
        f0, nf = int(model.mesh_faceadr[m]), int(model.mesh_facenum[m])
        n0, nn = int(model.mesh_normaladr[m]), int(model.mesh_normalnum[m])
        faces = model.mesh_face[f0:f0 + nf].astype(np.uint32)
        normals = np.zeros((nv, 3), dtype=np.float32)
        normals[faces.ravel()] = model.mesh_normal[n0:n0 + nn][
            model.mesh_facenormal[f0:f0 + nf].ravel()]
        meshes.append(Mesh(
            name=geom_name(model, g),
            pos=model.geom_pos[g].copy(),
            quat=model.geom_quat[g].copy(),
            vertices=model.mesh_vert[v0:v0 + nv].astype(np.float32),
            faces=faces,
            normals=normals,
            rgba=geom_rgba(model, g),
        ))
    return meshes


def urdf_from_model(model: mujoco.MjModel) -> str:
    """URDF of a compiled MuJoCo model.

    Every body becomes a link (with its inertial and visual primitives) whose frame
    is the MuJoCo body frame, the world body (and its static geoms) the root link
    `WORLD_FRAME`; a hinge becomes a ``revolute`` joint, a slide a
    ``prismatic`` joint and a jointless body a ``fixed`` joint; every site becomes a
    link attached by a ``fixed`` joint.

    Parameters
    ----------
    model : mujoco.MjModel
        The compiled model.

    Returns
    -------
    str
        The URDF document.

    Raises
    ------
    ValueError
        If a body has more than one joint or a ball/free joint, or a joint whose
        anchor is off the body origin or whose reference position is non-zero: a
        URDF joint moves the child link frame about its own origin, so such a
        model's body frames could not be reproduced.
    """
    robot_name = model_name(model) or "robot"
    robot = ET.Element("robot", name=robot_name)
    for b in range(model.nbody):
        name = link_name(model, b)
        link = ET.SubElement(robot, "link", name=name)
        for i, shape in enumerate(body_primitives(model, b)):
            _add_visual(link, f"{name}_visual{i}", shape)
        if b > 0:  # the world body has neither mass nor a parent
            _add_inertial(link, model, b)
            _add_body_joint(robot, model, b, link_name(model, model.body_parentid[b]), name)
    for s in range(model.nsite):
        name = site_name(model, s)
        ET.SubElement(robot, "link", name=name)
        joint = ET.SubElement(robot, "joint", name=f"{name}_fixed", type="fixed")
        _add_frame(
            joint,
            link_name(model, model.site_bodyid[s]),
            name,
            model.site_pos[s],
            model.site_quat[s],
        )
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def body_joint(model: mujoco.MjModel, b: int) -> int | None:
    """The joint that moves body ``b`` against its parent (None: attached fixed).

    The URDF and `FramePoses` describe only this tree: at most one hinge or slide
    joint per body, anchored at the body origin with ``ref = 0``.

    Raises
    ------
    ValueError
        For a body the tree cannot describe.
    """
    if model.body_jntnum[b] == 0:
        return None
    j = int(model.body_jntadr[b])
    if model.body_jntnum[b] > 1 or int(model.jnt_type[j]) not in _URDF_JOINT_TYPES:
        raise ValueError(f"body {link_name(model, b)!r}: only one hinge or slide joint per "
                         "body is supported")
    if np.any(model.jnt_pos[j] != 0) or model.qpos0[model.jnt_qposadr[j]] != 0:
        jname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"
        raise ValueError(f"joint {jname!r}: anchor must be at the body origin with ref=0")
    return j


def _add_body_joint(
    robot: ET.Element, model: mujoco.MjModel, b: int, parent: str, child: str
) -> None:
    """The URDF joint that attaches body ``b`` to its parent."""
    pos, quat = model.body_pos[b], model.body_quat[b]
    j = body_joint(model, b)
    if j is None:
        _add_frame(
            ET.SubElement(robot, "joint", name=f"{child}_fixed", type="fixed"),
            parent,
            child,
            pos,
            quat,
        )
        return
    jname = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"
    joint = ET.SubElement(robot, "joint", name=jname,
                          type=_URDF_JOINT_TYPES[int(model.jnt_type[j])])
    _add_frame(joint, parent, child, pos, quat)
    ET.SubElement(joint, "axis", xyz=_fmt(model.jnt_axis[j]))
    # URDF requires limits on revolute/prismatic joints; unlimited hinges get ±π.
    lower, upper = model.jnt_range[j] if model.jnt_limited[j] else (-math.pi, math.pi)
    ET.SubElement(
        joint, "limit", lower=repr(float(lower)), upper=repr(float(upper)), effort="0", velocity="0"
    )


def _add_frame(
    joint: ET.Element, parent: str, child: str, pos: np.ndarray, quat: np.ndarray
) -> None:
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)
    ET.SubElement(joint, "origin", xyz=_fmt(pos), rpy=_fmt(_rpy(quat)))


def _add_inertial(link: ET.Element, model: mujoco.MjModel, b: int) -> None:
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(
        inertial, "origin", xyz=_fmt(model.body_ipos[b]), rpy=_fmt(_rpy(model.body_iquat[b]))
    )
    ET.SubElement(inertial, "mass", value=repr(float(model.body_mass[b])))
    ixx, iyy, izz = (repr(float(v)) for v in model.body_inertia[b])
    # MuJoCo stores the principal inertia in the inertial frame: no products.
    ET.SubElement(inertial, "inertia", ixx=ixx, iyy=iyy, izz=izz, ixy="0", ixz="0", iyz="0")


def _add_visual(link: ET.Element, name: str, shape: Primitive) -> None:
    visual = ET.SubElement(link, "visual", name=name)
    ET.SubElement(visual, "origin", xyz=_fmt(shape.pos), rpy=_fmt(_rpy(shape.quat)))
    geometry = ET.SubElement(visual, "geometry")
    if shape.kind == "cylinder":
        ET.SubElement(
            geometry,
            "cylinder",
            radius=repr(float(shape.size[0] / 2)),
            length=repr(float(shape.size[2])),
        )
    elif shape.kind == "sphere":
        ET.SubElement(geometry, "sphere", radius=repr(float(shape.size[0] / 2)))
    else:
        ET.SubElement(geometry, "box", size=_fmt(shape.size))
    material = ET.SubElement(visual, "material", name=f"{name}_material")
    ET.SubElement(material, "color", rgba=_fmt(shape.rgba))


def _quat_to_mat(quat: np.ndarray) -> np.ndarray:
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=float))
    return mat.reshape(3, 3)


def _rpy(quat: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes, R = Rz(y) Ry(p) Rx(r)) of a wxyz quaternion."""
    r = _quat_to_mat(quat)
    cos_pitch = math.hypot(r[0, 0], r[1, 0])
    pitch = math.atan2(-r[2, 0], cos_pitch)
    if cos_pitch < 1e-9:
        # Gimbal lock (a capsule along x is exactly there): roll and yaw share one
        # axis, so put the whole rotation in roll. atan2 on the ~1e-17 leftovers of
        # the general formula would return arbitrary angles.
        return np.array([math.atan2(-r[1, 2], r[1, 1]), pitch, 0.0])
    return np.array([math.atan2(r[2, 1], r[2, 2]), pitch, math.atan2(r[1, 0], r[0, 0])])


def _fmt(values: np.ndarray) -> str:
    # repr keeps every digit, so the URDF reproduces the model exactly.
    return " ".join(repr(float(v)) for v in values)


#: A body's joint in `FramePoses`: MuJoCo joint type, axis, column of q.
_Joint = tuple[int, np.ndarray, int]


class FramePoses:
    """Poses of every body (but the world) and every site, for a batch of q.

    Both recorders draw the arm from these: `frames` lists body links first, then
    sites, named as in the URDF, and `parents` names the URDF parent link of each.
    `local` gives each frame's pose in its parent's frame: the URDF joint origin
    moved by the joint, what ROS's ``robot_state_publisher`` puts on ``/tf``; the
    viewers compose them along the tree (the MCAP ``/tf`` chain, Rerun's nested
    entities). It is evaluated over the whole batch at once: a recorder pays a few
    NumPy operations per frame for a block of samples instead of one
    ``mj_kinematics`` call per sample. The tree is the one `urdf_from_model`
    describes (each body attached by its offset and at most one hinge or slide joint
    at its origin); composed, the poses equal MuJoCo's ``xpos``/``xquat`` and
    ``site_xpos`` to rounding (test: 1e-12).
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        # Per frame: offset, rotation and (kind, axis, q column) of its joint.
        self._chain: list[tuple[np.ndarray, np.ndarray, _Joint | None]] = []
        for b in range(1, model.nbody):
            joint = None
            j = body_joint(model, b)
            if j is not None:
                # Column j of q: the joints in id order (`fsmc_mj.core.arm.joint_names`).
                joint = (int(model.jnt_type[j]), model.jnt_axis[j].copy(), j)
            self._chain.append((model.body_pos[b].copy(), model.body_quat[b].copy(), joint))
        for s in range(model.nsite):
            self._chain.append((model.site_pos[s].copy(), model.site_quat[s].copy(), None))
        self.bodies = [link_name(model, b) for b in range(1, model.nbody)]
        self.sites = [site_name(model, s) for s in range(model.nsite)]
        self.frames = self.bodies + self.sites
        # URDF parent link of each frame: a body's parent body, a site's body.
        self.parents = [link_name(model, int(model.body_parentid[b]))
                        for b in range(1, model.nbody)]
        self.parents += [link_name(model, int(model.site_bodyid[s])) for s in range(model.nsite)]

    def local(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pose of each frame in its parent's frame: positions, shape (N, frames, 3),
        and w, x, y, z quaternions, (N, frames, 4)."""
        q = np.asarray(q, dtype=float)
        n = len(q)
        pos, quat = [], []
        for offset, rotation, joint in self._chain:
            p, r = np.broadcast_to(offset, (n, 3)), np.broadcast_to(rotation, (n, 4))
            if joint is not None:
                kind, axis, column = joint
                if kind == _HINGE:
                    half = 0.5 * q[:, column]
                    r = _quat_mul(r, np.column_stack((np.cos(half), np.sin(half)[:, None] * axis)))
                else:  # slide: along the axis in the body frame
                    p = p + _rotate(r, q[:, column, None] * axis)
            pos.append(p)
            quat.append(r)
        return np.stack(pos, axis=1), np.stack(quat, axis=1)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products of w, x, y, z quaternions, row by row (``b`` may be one)."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b), -1, 0)
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


def _rotate(quat: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors ``v`` rotated by unit quaternions ``quat``: v + 2w(u×v) + 2u×(u×v)."""
    w, u = quat[..., :1], quat[..., 1:]
    uv = np.cross(u, np.broadcast_to(v, u.shape))
    return v + 2.0 * (w * uv + np.cross(u, uv))
