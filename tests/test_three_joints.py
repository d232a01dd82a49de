"""Recorders and what shows a run, on an arm of three joints (tests/models/three_link.xml):
names, frames, URDF, channels and entities come from the plant, not from two joints."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from fsmc_mj.core.errors import UserError
from fsmc_mj.core.metrics import format_value
from fsmc_mj.core.recording import RunInfo
from fsmc_mj.core.result import JOINT_ARRAYS, RunResult
from fsmc_mj.recorders import mcap_log
from fsmc_mj.recorders.mcap_log import McapRecorder, load_log, log_summary
from fsmc_mj.recorders.rerun_rec import RerunRecorder, replay, series
from fsmc_mj.recorders.urdf import FramePoses
from tests.conftest import THREE_LINK_PATH, cli, make_run_info, quat_matrix
from tests.test_rerun_rec import Rrd, feed

JOINTS = ("joint1", "joint2", "joint3")
N = 2500
FAULTS = ("0: gain joint3 [0.5, ∞) s",)


@pytest.fixture(scope="module")
def info() -> RunInfo:
    return make_run_info(FAULTS, THREE_LINK_PATH)


@pytest.fixture(scope="module")
def result(info: RunInfo) -> RunResult:
    rng = np.random.default_rng(33)
    arrays = {name: rng.standard_normal((N, info.model.nu)) for name in JOINT_ARRAYS}
    arrays["disturbance"][:2] = [[-0.0, np.inf, 5e-324], [np.nan, -1e-308, 0.0]]
    return RunResult(
        t=np.cumsum(rng.uniform(0.5e-3, 1.5e-3, N)),
        **arrays,
        fault_active=rng.random((N, len(FAULTS))) < 0.5,
        metrics={**{j: {"rmse": 0.1 * k, "max_steady_error": 0.5 + k, "settling_time": 1.0,
                        "tv_per_s": 10.0 + k} for k, j in enumerate(JOINTS)},
                 "run": {"samples": N}},
        scenario_name="three link",
    )


def record(out: Path, info: RunInfo, result: RunResult, ros2: bool = False) -> Path:
    """``result`` through a `McapRecorder`, in blocks as `simulate` hands them."""
    recorder = McapRecorder(out, flush_every=1000, ros2=ros2)
    recorder.start(info)
    for k in range(0, N, 700):
        recorder.write(result.window(k, k + 700))
    recorder.finish(result)
    assert recorder.path is not None
    return recorder.path


@pytest.fixture(scope="module", params=[False, True], ids=["default", "ros2"])
def log(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory,
        info: RunInfo, result: RunResult) -> Path:
    return record(tmp_path_factory.mktemp("three"), info, result, ros2=request.param)


def decoded(path: Path) -> dict[str, list]:
    """Every message of a log decoded by mcap's decoders, per topic."""
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[Ros2DecoderFactory(),
                                                   ProtobufDecoderFactory()])
        for _, channel, _, message in reader.iter_decoded_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append(message)
    return out


@pytest.mark.parametrize("reader", ["message indexes", "mcap's decoders"])
def test_the_log_round_trip_is_exact(log: Path, result: RunResult, reader: str,
                                     monkeypatch: pytest.MonkeyPatch) -> None:
    if reader == "mcap's decoders":
        monkeypatch.setattr(mcap_log, "channel_payloads", lambda *args: None)
    loaded = load_log(log)
    assert loaded.joints == 3 and len(loaded) == N
    # Every bit (equal_arrays would not take NaN for NaN).
    assert all(a.dtype == b.dtype and a.tobytes() == b.tobytes()
               for a, b in zip(loaded.arrays().values(), result.arrays().values(), strict=True))
    assert loaded.metrics == result.metrics


def test_channels_name_the_plants_joints_frames_and_links(log: Path, info: RunInfo,
                                                          result: RunResult) -> None:
    messages = decoded(log)
    states = messages["/joint_states"]
    assert len(states) == N and all(tuple(m.name) == JOINTS for m in states)
    assert np.array_equal([m.position for m in states[:5]], result.q[:5])
    # /tf moves every link (the ROS 2 flavour puts the fixed tip on /tf_static).
    children = {t.child_frame_id for m in messages["/tf"][:1] for t in m.transforms}
    children |= {t.child_frame_id for m in messages.get("/tf_static", []) for t in m.transforms}
    assert children == {"link1", "link2", "link3", "tip"}
    robot = ET.fromstring(messages["/robot_description"][0].data)
    assert [j.get("name") for j in robot.iter("joint") if j.get("type") == "revolute"] == list(
        JOINTS)
    assert {"link1", "link2", "link3", "tip"} <= {link.get("name") for link in robot.iter("link")}
    # Per-joint fields, by name: the third joint is there.
    fault, error = messages["/fault"], messages["/tracking_error"]
    assert [m.gain_joint3 for m in fault] == result.fault_gain[:, 2].tolist()
    assert [m.joint3_rate for m in error] == result.edot[:, 2].tolist()
    assert [m.q3 for m in messages["/reference"]] == result.q_ref[:, 2].tolist()
    lyapunov = [getattr(m, "V", None) or m.v for m in messages["/lyapunov"]]  # v in ROS 2
    assert lyapunov == (0.5 * (result.s * result.s).sum(axis=1)).tolist()


def test_the_summary_names_the_logs_joints(log: Path) -> None:
    assert log_summary(log)["joints"] == list(JOINTS)


def test_frame_poses_follow_every_joint(info: RunInfo) -> None:
    model, data = info.model, mujoco.MjData(info.model)
    poses = FramePoses(model)
    q = np.random.default_rng(1).uniform(-3, 3, (4, 3))
    positions, quats = poses.local(q)
    for k in range(len(q)):
        data.qpos[:] = q[k]
        mujoco.mj_kinematics(model, data)
        # Composed along the chain, the local poses put the tip where MuJoCo does.
        at, rotation = np.zeros(3), np.eye(3)
        for frame in ("link1", "link2", "link3", "tip"):
            i = poses.frames.index(frame)
            at = at + rotation @ positions[k, i]
            rotation = rotation @ quat_matrix(quats[k, i])
        np.testing.assert_allclose(at, data.site("tip").xpos, atol=1e-12)


@pytest.mark.parametrize("ros2", [False, True], ids=["default", "ros2"])
def test_a_log_of_no_sample_still_has_the_arms_joints(tmp_path: Path, info: RunInfo,
                                                       result: RunResult, ros2: bool) -> None:
    empty = result.window(0, 0)
    empty.metrics = result.metrics
    recorder = McapRecorder(tmp_path, ros2=ros2)
    recorder.start(info)
    recorder.finish(empty)
    assert recorder.path is not None
    loaded = load_log(recorder.path)
    assert (len(loaded), loaded.joints) == (0, 3)
    assert log_summary(recorder.path)["joints"] == list(JOINTS)


def test_a_joint_without_a_name_is_refused(tmp_path: Path, info: RunInfo) -> None:
    mjcf = THREE_LINK_PATH.read_text().replace('<joint name="joint3"', "<joint").replace(
        '<motor name="joint3_motor" joint="joint3"/>', "")
    bad = dataclasses.replace(info, model=mujoco.MjModel.from_xml_string(mjcf), mjcf_xml=mjcf)
    with pytest.raises(UserError, match="every joint of the arm needs a name"):
        McapRecorder(tmp_path).start(bad)


@pytest.mark.parametrize("name", ["joint-3", "t", "JOINT1", "joint1_rate"])
def test_a_joint_name_that_cannot_name_a_field_is_refused_before_any_file(
        tmp_path: Path, info: RunInfo, name: str) -> None:
    old = "joint3" if name != "joint1_rate" else "joint2"
    mjcf = THREE_LINK_PATH.read_text().replace(f'"{old}"', f'"{name}"')
    model = mujoco.MjModel.from_xml_string(mjcf)
    bad = dataclasses.replace(info, model=model, mjcf_xml=mjcf)
    with pytest.raises(UserError, match=f"field '{name}"):
        McapRecorder(tmp_path).start(bad)
    assert not list(tmp_path.iterdir())


@pytest.fixture(scope="module")
def rrd(tmp_path_factory: pytest.TempPathFactory, info: RunInfo, result: RunResult) -> Rrd:
    path = tmp_path_factory.mktemp("rrd") / "three.rrd"
    feed(RerunRecorder(rrd_path=path), info, result)
    return Rrd(path)


def test_the_recording_has_an_entity_per_joint_and_link(rrd: Rrd, result: RunResult) -> None:
    frames = {"/world/arm/link1", "/world/arm/link1/link2", "/world/arm/link1/link2/link3",
              "/world/arm/link1/link2/link3/tip"}
    plotted = {f"/{s.path}" for s in series(JOINTS)}
    assert "/plots/angle/joint3/q" in plotted and "/plots/fault/gain/joint3" in plotted
    assert {p: rrd.rows[p] for p in frames | plotted} == dict.fromkeys(frames | plotted, N)
    assert "Capsules3D:lengths" in rrd.static["/world/arm/link1/link2/link3/link3_geom"]
    _, e3 = rrd.column("/plots/error/joint3", "Scalars:scalars")
    np.testing.assert_array_equal(e3, result.e[:, 2])
    _, v = rrd.column("/plots/lyapunov/V", "Scalars:scalars")
    np.testing.assert_allclose(v, 0.5 * (result.s**2).sum(axis=1), rtol=1e-15)
    assert "| metric | unit | joint1 | joint2 | joint3 |" in rrd.text("/run/metrics")
    assert "| rmse | rad | 0 | 0.1 | 0.2 |" in rrd.text("/run/metrics")


def test_the_blueprint_has_every_joints_views(rrd: Rrd) -> None:
    views = rrd.views()
    for group in ("angle", "error", "torque", "fault/gain", "fault/offset", "disturbance"):
        assert {("TimeSeries", f"plots/{group}/{j}") for j in JOINTS} <= views


def chain(n: int) -> str:
    """MJCF of a planar chain of ``n`` hinged links, a motor each."""
    bodies = "".join(f'<body name="link{i}" pos="{0.5 if i > 1 else 0} 0 0">'
                     f'<joint name="joint{i}" axis="0 1 0"/>'
                     f'<geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.03"/>'
                     for i in range(1, n + 1))
    motors = "".join(f'<motor joint="joint{i}"/>' for i in range(1, n + 1))
    return (f"<mujoco><worldbody>{bodies}{'</body>' * n}</worldbody>"
            f"<actuator>{motors}</actuator></mujoco>")


def test_many_joints_spread_over_tabs_that_leave_each_plot_room(
        tmp_path: Path, info: RunInfo) -> None:
    mjcf = chain(7)
    model = mujoco.MjModel.from_xml_string(mjcf)
    seven = dataclasses.replace(info, model=model, mjcf_xml=mjcf, fault_labels=())
    run = RunResult(t=np.arange(20) * 1e-3,
                    **{name: np.zeros((20, 7)) for name in JOINT_ARRAYS})
    feed(RerunRecorder(rrd_path=tmp_path / "seven.rrd"), seven, run)
    recording = Rrd(tmp_path / "seven.rrd")
    names = {row.get("display_name") for row in recording.blueprint_components().values()}
    assert {"tracking joint1–joint3", "tracking joint4–joint6", "tracking joint7",
            "actuators joint1–joint3", "actuators joint7"} <= names
    plots = {name: (w, h) for name, (kind, w, h) in recording.layout(1400, 850).items()
             if kind == "TimeSeries"}
    # Six per joint (angle, error, torque; gain, offset, disturbance), and four shared:
    # every joint's error, every joint's sliding surface, V, the fault windows.
    assert len(plots) == 6 * 7 + 4
    assert not {name for name, (w, h) in plots.items() if h < 200 or w < 270}


def test_info_prints_a_metrics_column_per_joint_of_the_log(log: Path) -> None:
    code, out, err = cli("info", log)
    assert code == 0, err
    header = next(line for line in out.splitlines() if "metric" in line and "joint" in line)
    assert header.split()[1::2] == ["metric", *JOINTS]
    rmse = next(line for line in out.splitlines() if "rmse" in line)
    assert rmse.split()[1::2] == ["rmse", "0", "0.1", "0.2"]


def test_run_prints_a_row_per_joint_of_the_scenario(tmp_path: Path) -> None:
    chain = Path(__file__).parent / "scenarios" / "three_link.yaml"
    code, out, err = cli("run", chain, "--set", "duration=0.5", "--out", tmp_path)
    assert code == 0, err
    log = next(tmp_path.glob("*.mcap"))
    metrics = load_log(log).metrics
    rows = [line.split("│")[1:-1] for line in out.splitlines() if line.startswith("│")]
    assert [row[2].strip() for row in rows] == list(JOINTS)
    for row, joint in zip(rows, JOINTS, strict=True):
        assert row[3].strip() == format_value(metrics[joint]["max_steady_error"])


def test_the_mjcf_is_attached_under_its_models_name_and_replays(
        tmp_path: Path, log: Path, info: RunInfo, result: RunResult) -> None:
    with open(log, "rb") as f:
        names = {a.name: a.media_type for a in make_reader(f).iter_attachments()}
    assert names["three_link.xml"] == "application/xml" and "two_link.xml" not in names
    replay(log, rrd_path=tmp_path / "replayed.rrd")
    replayed = Rrd(tmp_path / "replayed.rrd")
    _, q3 = replayed.column("/plots/angle/joint3/q", "Scalars:scalars")
    np.testing.assert_array_equal(q3, result.q[:, 2])


def test_rosbags_reads_the_ros2_log_of_three_joints(tmp_path: Path, info: RunInfo,
                                                     result: RunResult) -> None:
    from rosbags.highlevel import AnyReader

    path = record(tmp_path, info, result, ros2=True)
    with AnyReader([path]) as reader:
        fault = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                 if c.topic == "/fault"]
    assert [m.gain_joint3 for m in fault] == result.fault_gain[:, 2].tolist()
    assert [list(m.active) for m in fault] == result.fault_active.tolist()
