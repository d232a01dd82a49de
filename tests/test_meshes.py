"""The arm's meshes in both logs: a Rerun ``Mesh3D`` per mesh geom under its body's
entity, a ``TriangleListPrimitive`` per mesh geom on the MCAP ``/scene`` locked to its
body's ``/tf`` frame; both MuJoCo's compiled mesh in the geom's pose. For the Jaco (its
meshes from dm_control) and a three-link chain given meshes of known vertices."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pyarrow as pa
import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import make_reader

from fsmc_mj import load_scenario, simulate
from fsmc_mj.core.plant import build_model
from fsmc_mj.recorders.mcap_log import McapRecorder
from fsmc_mj.recorders.rerun_rec import RerunRecorder, replay
from fsmc_mj.recorders.urdf import link_name
from tests.conftest import quat_matrix
from tests.test_jaco import JACO
from tests.test_rerun_rec import Rrd

THREE_LINK = Path(__file__).parent / "models" / "three_link.xml"
CHAIN = Path(__file__).parent / "scenarios" / "three_link.yaml"
MESH = int(mujoco.mjtGeom.mjGEOM_MESH)
#: Shell of each link of the chain: a box from x0 to x1, ±h in y and z, in the frame
#: its geom is given (pos, euler) in, off the box's centre so that MuJoCo re-centres it.
SHELLS = {
    "link1": ((0.1, 0.7, 0.05), "0.05 0.01 0", "0.3 0 0"),
    "link2": ((0.1, 0.5, 0.04), "0 0 0.02", "0 0.2 0.1"),
    "link3": ((0.05, 0.35, 0.03), "0 0 0", "0 0 0"),
}


def box(x0: float, x1: float, h: float) -> np.ndarray:
    return np.array([(x, y, z) for x in (x0, x1) for y in (-h, h) for z in (-h, h)])


def mesh_chain(tmp_path: Path) -> Path:
    """The three-link chain with a mesh shell on each link beside its capsule (the first
    coloured by a material, the others by their rgba)."""
    xml = THREE_LINK.read_text()
    vertices = {link: " ".join(repr(float(v)) for v in box(*size).ravel())
                for link, (size, _, _) in SHELLS.items()}
    assets = "".join(f'<mesh name="{link}_mesh" vertex="{v}"/>' for link, v in vertices.items())
    xml = xml.replace("<worldbody>", f'<asset>{assets}<material name="steel" '
                      'rgba="0.3 0.4 0.5 1"/></asset>\n  <worldbody>')
    for i, (link, (_, pos, euler)) in enumerate(SHELLS.items()):
        paint = 'material="steel"' if i == 0 else f'rgba="0.{i} 0.8 0.2 1"'
        geom = f'<geom name="{link}_geom"'
        head, tail = xml.split(geom)
        xml = (f'{head}<geom name="{link}_shell" type="mesh" mesh="{link}_mesh" pos="{pos}" '
               f'euler="{euler}" {paint}/>\n        {geom}{tail}')
    path = tmp_path / "mesh_chain.xml"
    path.write_text(xml)
    return path


def mesh_geoms(model: mujoco.MjModel) -> list[int]:
    return [g for g in range(model.ngeom) if int(model.geom_type[g]) == MESH]


def geom_mesh(model: mujoco.MjModel, g: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of geom ``g``'s compiled mesh."""
    m = model.geom_dataid[g]
    v0, f0 = model.mesh_vertadr[m], model.mesh_faceadr[m]
    return (model.mesh_vert[v0:v0 + model.mesh_vertnum[m]],
            model.mesh_face[f0:f0 + model.mesh_facenum[m]])


def geom_rgba(model: mujoco.MjModel, g: int) -> np.ndarray:
    matid = model.geom_matid[g]
    return model.mat_rgba[matid] if matid >= 0 else model.geom_rgba[g]


def first_messages(path: Path, *topics: str) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    with path.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=list(topics)):
            out.setdefault(channel.topic, message.data)
    return out


def world_poses(tf: FrameTransforms) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each frame's (position, rotation matrix) in ``world``, composing the chain."""
    local = {t.child_frame_id: (t.parent_frame_id,
                                np.array([t.translation.x, t.translation.y, t.translation.z]),
                                quat_matrix([t.rotation.w, t.rotation.x, t.rotation.y,
                                             t.rotation.z]))
             for t in tf.transforms}

    def pose(frame: str) -> tuple[np.ndarray, np.ndarray]:
        if frame == "world":
            return np.zeros(3), np.eye(3)
        parent, p, r = local[frame]
        pp, pr = pose(parent)
        return pp + pr @ p, pr @ r

    return {frame: pose(frame) for frame in local}


def rrd_meshes(rrd: Rrd) -> dict[str, pa.RecordBatch]:
    """The static components of each entity of a recording that holds a ``Mesh3D``."""
    batches = {chunk.entity_path: chunk.to_record_batch()
               for chunk in rrd.chunks if chunk.is_static}
    return {path: batch for path, batch in batches.items()
            if "Mesh3D:vertex_positions" in batch.schema.names}


@pytest.fixture(scope="module", params=["jaco", "mesh_chain"])
def logged(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
           ) -> tuple[mujoco.MjModel, np.ndarray, Path, Path]:
    """A short run of the arm with both recorders: its model, q of the first sample,
    the MCAP log and the .rrd."""
    tmp = tmp_path_factory.mktemp(request.param)
    if request.param == "jaco":
        sc = load_scenario(JACO, ["duration=0.02"])
    else:
        sc = load_scenario(CHAIN, [f"plant.model={mesh_chain(tmp)}", "duration=0.02"])
    mcap = McapRecorder(tmp)
    rerun = RerunRecorder(rrd_path=lambda: mcap.path.with_suffix(".rrd"))
    result = simulate(sc, recorders=[mcap, rerun])
    assert result.status == "ok"
    return build_model(sc), result.q[0], mcap.path, mcap.path.with_suffix(".rrd")


def test_scene_holds_each_mesh_geom_once_in_its_body_frame(
        logged: tuple[mujoco.MjModel, np.ndarray, Path, Path]) -> None:
    model, q0, mcap, _ = logged
    messages = first_messages(mcap, "/scene", "/tf")
    scene = SceneUpdate.FromString(messages["/scene"])
    tf = FrameTransforms.FromString(messages["/tf"])
    entities = {e.frame_id: e for e in scene.entities}
    # Every entity is drawn in a frame that /tf moves (or the root, world).
    assert set(entities) <= {t.child_frame_id for t in tf.transforms} | {"world"}
    assert all(e.frame_locked and e.id == e.frame_id for e in scene.entities)
    geoms = mesh_geoms(model)
    triangles = [t for e in scene.entities for t in e.triangles]
    assert len(triangles) == len(geoms) > 0
    assert sum(len(t.points) for t in triangles) == sum(
        model.mesh_vertnum[model.geom_dataid[g]] for g in geoms)
    data = mujoco.MjData(model)
    data.qpos[:] = q0
    mujoco.mj_kinematics(model, data)
    world = world_poses(tf)
    for body in sorted({int(model.geom_bodyid[g]) for g in geoms}):
        entity = entities[link_name(model, body)]
        body_geoms = [g for g in geoms if model.geom_bodyid[g] == body]
        assert len(entity.triangles) == len(body_geoms)
        for g, tri in zip(body_geoms, entity.triangles, strict=True):
            vertices, faces = geom_mesh(model, g)
            points = np.array([(p.x, p.y, p.z) for p in tri.points])
            np.testing.assert_array_equal(points, vertices)  # float32 values, exactly
            np.testing.assert_array_equal(np.array(tri.indices), faces.ravel())
            pose = tri.pose
            np.testing.assert_array_equal(
                [pose.position.x, pose.position.y, pose.position.z], model.geom_pos[g])
            np.testing.assert_array_equal(
                [pose.orientation.w, pose.orientation.x, pose.orientation.y,
                 pose.orientation.z], model.geom_quat[g])
            np.testing.assert_allclose([tri.color.r, tri.color.g, tri.color.b, tri.color.a],
                                       geom_rgba(model, g))
            # Placed by /tf, the mesh is where MuJoCo has it.
            origin, rotation = world[entity.frame_id]
            in_body = model.geom_pos[g] + points @ quat_matrix(model.geom_quat[g]).T
            in_world = origin + in_body @ rotation.T
            np.testing.assert_allclose(
                in_world, data.geom_xpos[g] + vertices @ data.geom_xmat[g].reshape(3, 3).T,
                atol=1e-9)


def test_rrd_logs_each_mesh_geom_once_under_its_body_entity(
        logged: tuple[mujoco.MjModel, np.ndarray, Path, Path]) -> None:
    model, _, _, rrd_path = logged
    rrd = Rrd(rrd_path)
    meshes = rrd_meshes(rrd)
    geoms = mesh_geoms(model)
    assert len(meshes) == len(geoms)
    for g in geoms:
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g)
        (path,) = [p for p in meshes if p.rsplit("/", 1)[-1] == name]
        # Under the entity of its body, which the body's Transform3D moves.
        body_path = path.rsplit("/", 1)[0]
        assert body_path.rsplit("/", 1)[-1] == link_name(model, int(model.geom_bodyid[g]))
        assert rrd.rows[body_path] > 0
        batch = meshes[path]

        def column(name: str, batch=batch) -> np.ndarray:
            return np.array(batch.column(name).to_pylist()[-1])

        vertices, faces = geom_mesh(model, g)
        np.testing.assert_array_equal(column("Mesh3D:vertex_positions"), vertices)
        np.testing.assert_array_equal(column("Mesh3D:triangle_indices"), faces)
        normals = column("Mesh3D:vertex_normals")
        assert normals.shape == vertices.shape
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-6)
        np.testing.assert_array_equal(column("InstancePoses3D:translations")[0],
                                      model.geom_pos[g].astype(np.float32))
        np.testing.assert_array_equal(column("InstancePoses3D:quaternions")[0],
                                      model.geom_quat[g][[1, 2, 3, 0]].astype(np.float32))
        rgba = int(column("Mesh3D:albedo_factor")[0])
        np.testing.assert_array_equal(
            [(rgba >> shift) & 0xFF for shift in (24, 16, 8, 0)],
            np.round(geom_rgba(model, g) * 255))


def test_the_chain_s_shells_are_where_its_mjcf_puts_them(tmp_path: Path) -> None:
    """What both logs take as the geom frame's mesh is where the MJCF gives the
    vertices: MuJoCo re-centres a mesh and moves its geom frame to make up for it."""
    model = mujoco.MjModel.from_xml_path(str(mesh_chain(tmp_path)))
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)  # q = 0: the links along x
    for link, (size, pos, euler) in SHELLS.items():
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{link}_shell")
        assert np.linalg.norm(model.geom_pos[g] - np.fromstring(pos, sep=" ")) > 1e-3
        vertices, _ = geom_mesh(model, g)
        quat = np.empty(4)
        mujoco.mju_euler2Quat(quat, np.fromstring(euler, sep=" "), "xyz")
        given = np.fromstring(pos, sep=" ") + box(*size) @ quat_matrix(quat).T
        body = model.geom_bodyid[g]
        placed = data.geom_xpos[g] + vertices @ data.geom_xmat[g].reshape(3, 3).T
        expected = data.xpos[body] + given @ data.xmat[body].reshape(3, 3).T
        np.testing.assert_allclose(np.sort(placed, axis=0), np.sort(expected, axis=0),
                                   atol=1e-6)


def test_a_replay_of_the_log_draws_the_meshes_of_the_live_run(
        logged: tuple[mujoco.MjModel, np.ndarray, Path, Path], tmp_path: Path) -> None:
    # The MJCF attachment compiles to the same meshes (the Jaco's from dm_control's files).
    _, _, mcap, rrd_path = logged
    replay(mcap, rrd_path=tmp_path / "replay.rrd")

    def components(path: Path) -> dict[str, list]:
        return {entity: batch.select([n for n in batch.schema.names if ":" in n]).to_pylist()
                for entity, batch in rrd_meshes(Rrd(path)).items()}

    live = components(rrd_path)
    assert live and components(tmp_path / "replay.rrd") == live
