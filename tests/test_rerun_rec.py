"""Rerun recorder: the .rrd appears atomically, the entity-path contract and blueprint,
replay of an MCAP log, live streaming to and serving for a gRPC viewer."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import time
import uuid
import warnings
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import mujoco
import numpy as np
import pytest
import rerun as rr
import rerun.chunk as rc
import rerun_cli

from fsmc_mj.core.recording import RunInfo
from fsmc_mj.core.result import JOINT_ARRAYS, RunResult
from fsmc_mj.recorders.mcap_log import McapRecorder
from fsmc_mj.recorders.rerun_rec import (
    EYE_FOV_Y,
    EYE_MIN_ASPECT,
    FAULT_LANE_STEP,
    FILE_WRITER_FAILED,
    RerunRecorder,
    _code_block,
    arm_eye,
    recording_id,
    replay,
    series,
)
from tests.conftest import PAPER_JOINTS, cli, make_run_info, quat_matrix

# The binary itself: the `rerun` wrapper script runs it as a child that outlives a kill.
RERUN_BIN = Path(rerun_cli.__file__).with_name("rerun")
QUIET_ENV = {**os.environ, "RUST_LOG": "error"}
SERIES = series(PAPER_JOINTS)
N = 3000
BLOCK = 700
FAULT_LABELS = ("0: gain joint1 [0.5, 1.5) s", "1: offset joint2 [1, ∞) s", "2: stuck joint1")

#: Entities the contract promises for the two-link model.
STATIC_PATHS = {
    "/world",
    "/world/base/base",
    "/world/arm/link1/link1_geom",
    "/world/arm/link1/link2/link2_geom",
    "/world/arm/link1/link2/tip",
    "/run/scenario",
    "/run/scenario_file",
    "/run/status",
    "/run/metrics",
} | {f"/{s.path}" for s in SERIES}
#: The link frames, each nested under its parent as in the URDF.
FRAME_CHAIN = ("/world/arm/link1", "/world/arm/link1/link2", "/world/arm/link1/link2/tip")
FRAME_PATHS = set(FRAME_CHAIN)
TEMPORAL_PATHS = FRAME_PATHS | {f"/{s.path}" for s in SERIES}
#: Origins of the time-series views of the default blueprint.
PLOT_ORIGINS = {
    *(f"plots/{group}/{j}" for group in ("angle", "error", "torque", "fault/gain",
                                         "fault/offset", "disturbance")
      for j in ("joint1", "joint2")),
    "plots/sliding_surface",
    "plots/error",
    "plots/lyapunov",
    "plots/fault/active",
}


@pytest.fixture(scope="module", autouse=True)
def _quiet_rerun() -> None:
    subprocess.run(
        [RERUN_BIN, "analytics", "disable"], env=QUIET_ENV, capture_output=True, timeout=20
    )


@pytest.fixture(scope="module")
def info() -> RunInfo:
    return make_run_info(FAULT_LABELS)


@pytest.fixture(scope="module")
def result() -> RunResult:
    rng = np.random.default_rng(7)
    # t = k·1 ms: k·1e-3·1e9 is not an integer in floating point, so this checks rounding.
    t = np.arange(N) * 1e-3
    active = np.zeros((N, len(FAULT_LABELS)), dtype=bool)
    active[500:1500, 0] = active[1000:, 1] = True  # entry 2 never acts
    return RunResult(
        t=t,
        **{name: rng.standard_normal((N, 2)) for name in JOINT_ARRAYS},
        fault_active=active,
        status="diverged",
        status_time=float(t[-1]),
        status_reason="joint speed above 100 rad/s",
        metrics={
            "joint1": {"rmse": 0.125, "settling_time": math.inf, "band_entry_time": math.nan},
            "joint2": {"rmse": 0.123456789, "settling_time": 1.5, "band_entry_time": 0.25},
            "run": {"share": 0.5, "complete": False},
        },
        scenario_name="unit test",
    )


def feed(rec: RerunRecorder | McapRecorder, info: RunInfo, result: RunResult) -> None:
    """Start, write in blocks of `BLOCK` and finish, as `simulate` does."""
    rec.start(info)
    for start in range(0, len(result), BLOCK):
        rec.write(result.window(start, start + BLOCK))
    rec.finish(result)


class Rrd:
    """What a recording holds: temporal rows and static components per entity."""

    def __init__(self, path: Path) -> None:
        with warnings.catch_warnings():
            # A file still being written by `rerun --save` has no footer yet.
            warnings.simplefilter("ignore")
            reader = rc.RrdReader(path)
            self.recordings = reader.recordings()
            self.chunks = list(reader.stream()) if self.recordings else []
            blueprints = reader.blueprints()
            self.blueprint = list(reader.stream(store=blueprints[0])) if blueprints else []
        self.rows: Counter[str] = Counter()
        self.static: dict[str, set[str]] = {}
        for chunk in self.chunks:
            if chunk.is_static:
                names = chunk.to_record_batch().schema.names
                self.static.setdefault(chunk.entity_path, set()).update(names)
            else:
                self.rows[chunk.entity_path] += chunk.num_rows

    def column(self, path: str, component: str) -> tuple[np.ndarray, np.ndarray]:
        """Nanosecond ``sim_time`` and the (single-instance) values of one component, in
        time order."""
        times, values = [], []
        for chunk in self.chunks:
            if chunk.entity_path == path and not chunk.is_static:
                batch = chunk.to_record_batch()
                times.append(batch.column("sim_time").cast("int64").to_numpy())
                values.extend(batch.column(component).to_pylist())
        t = np.concatenate(times)
        order = np.argsort(t, kind="stable")
        return t[order], np.array(values, dtype=float)[order, 0]

    def text(self, path: str) -> str:
        """The last text logged to ``path`` (a static log replaces the one before)."""
        texts = [chunk.to_record_batch().column("TextDocument:text").to_pylist()[-1][0]
                 for chunk in self.chunks if chunk.entity_path == path]
        if not texts:
            raise KeyError(path)
        return texts[-1]

    def blueprint_components(self) -> dict[str, dict[str, object]]:
        """Last value of each component of each blueprint entity (``view/…``,
        ``container/…``, ``viewport``, ``…/EyeControls3D``), single values unwrapped."""
        out: dict[str, dict[str, object]] = {}
        for chunk in self.blueprint:
            batch = chunk.to_record_batch()
            row = out.setdefault(chunk.entity_path.lstrip("/"), {})
            for name in batch.schema.names:
                if ":" in name:
                    value = batch.column(name).to_pylist()[-1]
                    row[name.split(":")[1]] = value[0] if len(value) == 1 else value
        return out

    def views(self) -> set[tuple[str, str]]:
        """(view class, origin) of every view of the blueprint."""
        return {
            (row["class_identifier"], row["space_origin"].lstrip("/"))
            for row in self.blueprint_components().values() if "class_identifier" in row
        }

    def eye(self) -> dict[str, object]:
        """The components of the one ``EyeControls3D`` of the blueprint."""
        (eye,) = [row for path, row in self.blueprint_components().items()
                  if path.endswith("/EyeControls3D")]
        return eye

    def layout(self, width: float, height: float) -> dict[str, tuple[str, float, float]]:
        """(class, width, height) in pixels of each view (by name) for a viewer window of
        ``width`` × ``height``, splitting containers by their shares as Rerun does.
        Rerun's chrome, measured on screenshots: the top bar (36 px) and the collapsed
        time panel (30 px) take the height; a tab bar or a view title takes 28 px."""
        rows = self.blueprint_components()
        sizes: dict[str, tuple[str, float, float]] = {}

        def place(path: str, w: float, h: float) -> None:
            row = rows[path]
            if "class_identifier" in row:
                sizes[row["display_name"]] = (row["class_identifier"], w, h - 28)
                return
            contents = row["contents"] if isinstance(row["contents"], list) else [row["contents"]]
            kind = row["container_kind"]  # 1 tabs, 2 horizontal, 3 vertical (no grids)
            assert kind in (1, 2, 3), f"{path}: container kind {kind}"
            shares = np.array(row.get("col_shares" if kind == 2 else "row_shares")
                              or [1.0] * len(contents), dtype=float)
            for child, share in zip(contents, shares / shares.sum(), strict=True):
                if kind == 1:
                    place(child, w, h - 28)
                else:
                    place(child, w * share if kind == 2 else w, h * share if kind == 3 else h)

        root = uuid.UUID(bytes=bytes(rows["viewport"]["root_container"]))
        place(f"container/{root}", width, height - 36 - 30)
        return sizes


@pytest.fixture(scope="module")
def recorded(
    tmp_path_factory: pytest.TempPathFactory, info: RunInfo, result: RunResult
) -> tuple[Path, list[tuple[bool, bool]]]:
    """The synthetic run saved to an .rrd, and (final exists, part exists) after start,
    after the writes and after finish."""
    path = tmp_path_factory.mktemp("rrd") / "run.rrd"
    rec = RerunRecorder(rrd_path=path)
    part = path.with_name("run.rrd.part")
    seen = []
    rec.start(info)
    seen.append((path.exists(), part.exists()))
    for start in range(0, N, BLOCK):
        rec.write(result.window(start, start + BLOCK))
    seen.append((path.exists(), part.exists()))
    rec.finish(result)
    seen.append((path.exists(), part.exists()))
    return path, seen


def assert_verifies(path: Path) -> None:
    """`rerun rrd verify`: a complete file, footer included."""
    verify = subprocess.run(
        [RERUN_BIN, "rrd", "verify", str(path)], env=QUIET_ENV, capture_output=True, timeout=30
    )
    assert verify.returncode == 0, verify.stderr.decode()


def test_rrd_appears_only_on_finish_and_verifies(recorded: tuple[Path, list]) -> None:
    path, seen = recorded
    assert seen == [(False, True), (False, True), (True, False)]
    assert_verifies(path)


def test_rrd_holds_the_entity_contract(
    recorded: tuple[Path, list], info: RunInfo, result: RunResult
) -> None:
    rrd = Rrd(recorded[0])
    (store,) = rrd.recordings
    assert store.application_id == "fsmc_mj"
    assert store.recording_id == recording_id("unit test", 42)
    assert STATIC_PATHS.issubset(rrd.static)
    assert "Capsules3D:lengths" in rrd.static["/world/arm/link1/link1_geom"]
    assert "Points3D:positions" in rrd.static["/world/arm/link1/link2/tip"]
    assert {p: rrd.rows[p] for p in TEMPORAL_PATHS} == dict.fromkeys(TEMPORAL_PATHS, N)
    # The divergence, and each fault's onset and end (an entry active to the end has none).
    assert rrd.rows["/run/events"] == 4
    for i in range(len(FAULT_LABELS)):
        # Each entry in its own lane: i while off, i + FAULT_LANE_STEP while on.
        t_ns, lane = rrd.column(f"/plots/fault/active/{i}", "Scalars:scalars")
        np.testing.assert_array_equal(lane, i + FAULT_LANE_STEP * result.fault_active[:, i])
        assert i <= lane.min() and lane.max() < i + 1
    events = [
        (int(t), text)
        for chunk in rrd.chunks if chunk.entity_path == "/run/events"
        for t, (text,) in zip(chunk.to_record_batch().column("sim_time").cast("int64").to_pylist(),
                              chunk.to_record_batch().column("TextLog:text").to_pylist(),
                              strict=True)
    ]
    assert sorted(e for e in events if e[1].startswith("fault")) == [
        (500_000_000, f"fault on: {FAULT_LABELS[0]}"),
        (1_000_000_000, f"fault on: {FAULT_LABELS[1]}"),
        (1_500_000_000, f"fault off: {FAULT_LABELS[0]}"),
    ]

    t_ns, e1 = rrd.column("/plots/error/joint1", "Scalars:scalars")
    np.testing.assert_array_equal(t_ns, np.arange(N) * 1_000_000)
    np.testing.assert_array_equal(e1, result.e[:, 0])
    _, v = rrd.column("/plots/lyapunov/V", "Scalars:scalars")
    np.testing.assert_allclose(v, 0.5 * (result.s**2).sum(axis=1), rtol=1e-15)
    _, tau = rrd.column("/plots/torque/joint2/applied", "Scalars:scalars")
    np.testing.assert_array_equal(tau, result.tau_applied[:, 1])

    # Frame poses: each in its parent entity's frame, quaternions x, y, z, w; composed
    # down the entity tree (as the viewer does) they are MuJoCo's world poses.
    columns = [(rrd.column(path, "Transform3D:translation")[1],
                rrd.column(path, "Transform3D:quaternion")[1]) for path in FRAME_CHAIN]
    data = mujoco.MjData(info.model)
    for k in (0, 1234, N - 1):
        data.qpos[:] = result.q[k]
        mujoco.mj_kinematics(info.model, data)
        at, turned = np.zeros(3), np.eye(3)
        world = []
        for translation, quat in columns:
            local = quat_matrix(quat[k][[3, 0, 1, 2]])  # Rerun's x, y, z, w to w, x, y, z
            at, turned = at + turned @ translation[k], turned @ local
            world.append((at, turned))
        np.testing.assert_allclose(world[1][1].ravel(), data.body("link2").xmat, atol=1e-6)
        np.testing.assert_allclose(world[2][0], data.site("tip").xpos, atol=1e-6)

    assert rrd.text("/run/scenario") == f"```yaml\n{info.resolved_yaml.rstrip()}\n```\n"
    assert "diverged" in rrd.text("/run/status")


def test_text_panels_are_formatted(recorded: tuple[Path, list]) -> None:
    rrd = Rrd(recorded[0])
    status, metrics = rrd.text("/run/status"), rrd.text("/run/metrics")
    assert status.startswith("# diverged\n")
    for row in ("| scenario | unit test |", "| seed | 42 |", "| status time | 2.999 s |",
                "| status reason | joint speed above 100 rad/s |", "| samples | 3000 |",
                "| duration | 2.999 s |", "| git_commit | `0123abc` |"):
        assert row in status
    # Units, 4 significant digits, "—" for NaN, one column per joint.
    for row in ("| metric | unit | joint1 | joint2 |", "| rmse | rad | 0.125 | 0.1235 |",
                "| settling_time | s | inf | 1.5 |", "| band_entry_time | s | — | 0.25 |",
                "## run", "| share |  | 0.5 |", "| complete |  | no |"):
        assert row in metrics
    for text in (status, metrics):
        assert "``" not in text  # no empty code span


def test_scenario_text_with_backticks_stays_one_block() -> None:
    doc = _code_block("a: '```'\n", "yaml")
    assert doc.text.as_arrow_array().to_pylist() == ["````yaml\na: '```'\n````\n"]


def test_replay_names_the_run_once(tmp_path: Path, recorded: tuple[Path, list],
                                   info: RunInfo, result: RunResult) -> None:
    mcap = McapRecorder(tmp_path)
    feed(mcap, info, result)
    out = tmp_path / "replay.rrd"
    replay(mcap.path, rrd_path=out)
    # The run record's own keys (seed, samples, ...) are rows, not also metadata.
    status = Rrd(out).text("/run/status")
    assert status.count("seed") == 1 and status.count("2.999 s") == 2  # status time, duration
    for key in ("scenario_name", "sample_count", "duration_s", "status_reason"):
        assert key not in status
    live = Rrd(recorded[0]).text("/run/status")
    assert status.split("## run")[0] == live.split("## run")[0]


def test_blueprint_has_the_arm_and_every_plot(recorded: tuple[Path, list]) -> None:
    views = Rrd(recorded[0]).views()
    assert ("3D", "world") in views
    assert {("TimeSeries", origin) for origin in PLOT_ORIGINS}.issubset(views)
    assert ("TextDocument", "run/status") in views
    assert ("TextLog", "run/events") in views


def test_joints_sharing_a_view_each_have_their_own_colour() -> None:
    # The tracking errors and the sliding surfaces of every joint are a view each: ten
    # joints, ten colours.
    joints = tuple(f"joint_{i}" for i in range(1, 11))
    for view in ("plots/sliding_surface/", "plots/error/"):
        colors = [line.color for line in series(joints) if line.path.startswith(view)]
        assert len(colors) == len(set(colors)) == 10, view


def test_blueprint_eye_is_fixed_from_the_model(recorded: tuple[Path, list], info: RunInfo
                                              ) -> None:
    eye = Rrd(recorded[0]).eye()
    expected = arm_eye(info.model)
    np.testing.assert_allclose(eye["position"], expected.position, rtol=1e-6)
    np.testing.assert_allclose(eye["look_target"], expected.look_target, atol=1e-6)
    np.testing.assert_allclose(eye["eye_up"], expected.eye_up, atol=1e-6)


def test_every_plot_has_room_for_its_axes(recorded: tuple[Path, list]) -> None:
    rrd = Rrd(recorded[0])
    rows = [row["contents"] for row in rrd.blueprint_components().values()
            if row.get("container_kind") == 3]  # vertical containers
    assert rows and max(len(r) if isinstance(r, list) else 1 for r in rows) <= 3
    sizes = rrd.layout(1400, 850)
    plots = {name: (w, h) for name, (kind, w, h) in sizes.items() if kind == "TimeSeries"}
    assert len(plots) == len(PLOT_ORIGINS)
    # ~200 px: room for four y labels; ~280 px for the title and the time labels.
    small = {name: (round(w), round(h)) for name, (w, h) in plots.items() if h < 200 or w < 270}
    assert not small
    # The arm's view is at least as wide as tall, as `arm_eye` assumes.
    kind, w, h = sizes["arm"]
    assert kind == "3D" and w >= EYE_MIN_ASPECT * h


#: Test arms for `arm_eye`: a small planar arm turning about z, away from the origin,
#: and an arm whose second hinge turns about another axis.
FLAT_ARM = """<mujoco><worldbody><body pos="2 3 1"><joint axis="0 0 1"/>
  <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.01"/>
  <body pos="0.1 0 0"><joint axis="0 0 -1"/><geom type="box" pos="0.05 0 0" size="0.05 0.01 0.01"/>
  <body pos="0.1 0 0"><joint axis="0 0 1"/><geom type="sphere" pos="0.02 0 0" size="0.02"/>
  </body></body></body></worldbody></mujoco>"""
SPATIAL_ARM = """<mujoco><worldbody><geom type="cylinder" size="0.2 0.1"/>
  <body pos="0 0 0.1"><joint axis="0 0 1"/><geom type="capsule" fromto="0 0 0 0 0 1" size="0.05"/>
  <body pos="0 0 1"><joint axis="0 1 0"/><geom type="capsule" fromto="0 0 0 1.5 0 0" size="0.05"/>
  </body></body></worldbody></mujoco>"""


@pytest.mark.parametrize(
    ("xml", "axis"),
    [(None, (0.0, 1.0, 0.0)), (FLAT_ARM, (0.0, 0.0, -1.0)), (SPATIAL_ARM, None)],
    ids=["paper arm", "small arm about z", "spatial arm"],
)
def test_arm_eye_keeps_the_whole_reach_in_view(
    info: RunInfo, xml: str | None, axis: tuple[float, float, float] | None
) -> None:
    model = info.model if xml is None else mujoco.MjModel.from_xml_string(xml)
    eye = arm_eye(model)
    forward = eye.forward
    if axis is not None:  # planar: along the joint axis (from -y; from above)
        np.testing.assert_allclose(forward, axis, atol=1e-12)
    else:
        assert np.linalg.norm(np.cross(forward, [0.0, 0.0, 1.0])) > 0.5  # not along a joint
        assert np.linalg.norm(np.cross(forward, [0.0, 1.0, 0.0])) > 0.5
    assert abs(forward @ eye.eye_up) < 1e-12
    half = math.atan(math.tan(EYE_FOV_Y / 2) * EYE_MIN_ASPECT)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(3)
    widest = 0.0
    for q in rng.uniform(-math.pi, math.pi, (300, model.nq)):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        for g in range(model.ngeom):
            ray = data.geom_xpos[g] - eye.position
            far = np.linalg.norm(ray)
            # Angle off the view axis of the geom's bounding sphere's far edge.
            edge = math.acos(np.clip(ray @ forward / far, -1, 1)) + math.asin(
                model.geom_rbound[g] / far)
            widest = max(widest, edge)
    assert widest <= half
    # Not so far that the arm is lost: the reach fills most of the view.
    assert widest > 0.6 * half


def test_abort_leaves_no_file(tmp_path: Path, info: RunInfo, result: RunResult) -> None:
    path = tmp_path / "aborted.rrd"
    rec = RerunRecorder(rrd_path=path)
    rec.start(info)
    rec.write(result.window(0, BLOCK))
    rec.abort()
    rec.abort()  # idempotent
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(RuntimeError):
        rec.write(result.window(0, BLOCK))


def test_needs_a_sink() -> None:
    with pytest.raises(ValueError, match="rrd_path, connect or serve"):
        RerunRecorder()


def test_replay_of_mcap_log_matches_live_recording(
    tmp_path: Path, recorded: tuple[Path, list], info: RunInfo, result: RunResult
) -> None:
    mcap = McapRecorder(tmp_path)
    feed(mcap, info, result)
    assert mcap.path is not None
    out = tmp_path / "replay.rrd"
    replay(mcap.path, rrd_path=out)
    live, replayed = Rrd(recorded[0]), Rrd(out)
    assert replayed.recordings[0].recording_id == live.recordings[0].recording_id
    assert set(replayed.static) == set(live.static)
    assert replayed.rows == live.rows
    assert replayed.views() == live.views()
    assert replayed.eye() == live.eye()
    for path in ("/plots/angle/joint1/q", "/world/arm/link1"):
        component = "Transform3D:quaternion" if path.startswith("/world") else "Scalars:scalars"
        for a, b in zip(
            replayed.column(path, component), live.column(path, component), strict=True
        ):
            np.testing.assert_array_equal(a, b)
    assert replayed.text("/run/scenario_file") == f"```yaml\n{info.scenario_text.rstrip()}\n```\n"
    assert "diverged" in replayed.text("/run/status")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(predicate, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.1)
    return False


def port_open(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


@contextmanager
def rerun_process(*args: str) -> Iterator[subprocess.Popen]:
    """The rerun binary in its own process group, killed with the group on exit."""
    proc = subprocess.Popen(
        [RERUN_BIN, *args],
        env=QUIET_ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        yield proc
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)


def rows_arrived(path: Path, n: int) -> bool:
    try:
        return Rrd(path).rows["/plots/error/joint1"] >= n
    except Exception:  # not written yet, or cut mid-record
        return False


def test_live_stream_reaches_a_grpc_server(
    tmp_path: Path, info: RunInfo, result: RunResult
) -> None:
    port, got = free_port(), tmp_path / "received.rrd"
    short = result.window(0, 500)
    # `rerun --save` hosts a headless gRPC server and writes what it receives.
    with rerun_process("--port", str(port), "--save", str(got)):
        assert wait_for(lambda: port_open(port)), "rerun gRPC server did not start"
        feed(RerunRecorder(connect=f"rerun+http://127.0.0.1:{port}/proxy"), info, short)
        assert wait_for(lambda: rows_arrived(got, 500)), "streamed rows did not arrive"
    assert Rrd(got).recordings[0].recording_id == recording_id("unit test", 42)


def test_serve_keeps_the_run_for_a_late_viewer(
    tmp_path: Path, info: RunInfo, result: RunResult
) -> None:
    port, got = free_port(), tmp_path / "pulled.rrd"
    rec = RerunRecorder(serve=True, serve_port=port)
    try:
        feed(rec, info, result.window(0, 500))
        assert rec.serve_uri is not None and str(port) in rec.serve_uri
        # A viewer that connects after the run still gets all of it.
        with rerun_process(rec.serve_uri, "--save", str(got), "--port", str(free_port())):
            assert wait_for(lambda: rows_arrived(got, 500)), "served rows did not arrive"
    finally:
        rec.close()
    assert wait_for(lambda: not port_open(port)), "gRPC server still up after close"


def test_unreachable_viewer_costs_a_warning_not_the_file(
    tmp_path: Path, info: RunInfo, result: RunResult
) -> None:
    path = tmp_path / "run.rrd"
    rec = RerunRecorder(rrd_path=path, connect=f"rerun+http://127.0.0.1:{free_port()}/proxy")
    # Rerun waits ~5 s for the connection at start and ~6 s at finish.
    with pytest.warns(RuntimeWarning, match="Rerun"):
        feed(rec, info, result.window(0, 500))
    assert_verifies(path)
    assert Rrd(path).rows["/plots/error/joint1"] == 500


def _failing_file_writer(self, **_: object) -> None:
    # What Rerun's flush raises when its file writer stopped on a failed write (seen on
    # a full tmpfs: "No space left on device" from the writer thread).
    raise RuntimeError(FILE_WRITER_FAILED)


def test_failed_file_writer_fails_the_recording(
    tmp_path: Path, info: RunInfo, result: RunResult, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(rr.RecordingStream, "flush", _failing_file_writer)
    path = tmp_path / "run.rrd"
    with pytest.raises(OSError, match="could not write the recording") as exc:
        feed(RerunRecorder(rrd_path=path), info, result.window(0, 500))
    assert exc.value.filename == str(path)
    assert list(tmp_path.iterdir()) == []  # neither the .rrd nor its .part


def test_run_with_a_failed_rrd_is_one_line_and_exit_2(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(rr.RecordingStream, "flush", _failing_file_writer)
    code, _, err = cli("run", "paper/cgf_40", "--set", "duration=3.1", "--rerun", "save",
                       "--out", tmp_path)
    assert code == 2
    assert err.count("\n") == 1 and "could not write the recording" in err, err
    assert not list(tmp_path.glob("*.rrd*"))


def test_a_recording_without_its_footer_is_not_kept(
    tmp_path: Path, info: RunInfo, result: RunResult, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A full disk can fail only the last write, the footer at close, which Rerun logs
    # but does not raise: the file is then cut off.
    def cut_off(self) -> None:
        real_disconnect(self)
        part = path.with_name(path.name + ".part")
        part.write_bytes(part.read_bytes()[:-100])

    real_disconnect = rr.RecordingStream.disconnect
    monkeypatch.setattr(rr.RecordingStream, "disconnect", cut_off)
    path = tmp_path / "run.rrd"
    with pytest.raises(OSError, match="no footer"):
        feed(RerunRecorder(rrd_path=path), info, result.window(0, 500))
    assert list(tmp_path.iterdir()) == []


def test_a_streamed_cli_run_s_recording_says_how_long_it_ran(tmp_path: Path) -> None:
    # `fsmc-mj run` keeps no samples: the status panel counts what was sent.
    code, _, err = cli("run", "paper/cgf_40", "--set", "duration=2.5", "--set",
                       "metrics.steady_state_from=1.0", "--rerun", "save",
                       "--out", tmp_path)
    assert code == 0, err
    status = Rrd(next(tmp_path.glob("*.rrd"))).text("/run/status")
    assert "| samples | 2500 |" in status and "| duration | 2.499 s |" in status
