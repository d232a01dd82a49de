"""References on n joints against their equations (sinusoid, min_jerk, csv), their
one-line input errors, the range check at load and the time-at-limit metric."""

from __future__ import annotations

import csv
import hashlib
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from fsmc_mj import load_scenario, simulate
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.metrics import format_value
from fsmc_mj.core.references import MinJerk, Tabulated, make_reference
from fsmc_mj.sweep import run_sweep
from tests.conftest import THREE_LINK_PATH, cli

JACO = ("joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6")
HOME = [0.0, 2.356194490192345, 1.5707963267948966, 0.0, 0.0, 0.0]
#: Keys every Jaco scenario here shares: its own model as the nominal one.
JACO_BASE = {"name": "j", "duration": 2.0, "plant": {"builtin": "jaco"},
             "initial": {"from_reference": True},
             "controller": {"kind": "pd", "model": {"kind": "mujoco"}}}
CHAIN_BASE = {"name": "c", "duration": 2.0, "plant": {"model": str(THREE_LINK_PATH)},
              "controller": {"kind": "pd", "model": {"kind": "mujoco"}}}


def write(tmp_path: Path, scenario: dict, name: str = "s.yaml") -> Path:
    """``scenario`` as a YAML file in ``tmp_path`` (block style: one key a line)."""
    path = tmp_path / name
    path.write_text(yaml.safe_dump(scenario, sort_keys=False))
    return path


def finite_differences(ref, t: np.ndarray, h: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
    """Central differences of q_d and q̇_d at ``t``."""
    plus, minus = ref.at(t + h), ref.at(t - h)
    return (plus.q - minus.q) / (2 * h), (plus.qdot - minus.qdot) / (2 * h)


# ------------------------------------------------------------------------- sinusoid


@pytest.mark.parametrize("base, n", [(CHAIN_BASE, 3), (JACO_BASE, 6)])
def test_sinusoid_on_n_joints_is_its_equation(base: dict, n: int) -> None:
    rng = np.random.default_rng(n)
    amplitude, frequency = rng.uniform(0.05, 0.3, n), rng.uniform(0.1, 0.6, n)
    phase = rng.uniform(-3, 3, n)
    offset = np.array(HOME) if n == 6 else rng.uniform(-1, 1, n)
    sc = load_scenario({**base, "reference": {
        "kind": "sinusoid", "amplitude": amplitude.tolist(), "frequency": frequency.tolist(),
        "phase": phase.tolist(), "offset": offset.tolist()}})
    ref = make_reference(sc.reference)
    t = np.linspace(0, 2, 41)
    arg = 2 * np.pi * frequency * t[:, None] + phase
    got = ref.at(t)
    np.testing.assert_allclose(got.q, offset + amplitude * np.sin(arg), rtol=0, atol=1e-14)
    w = 2 * np.pi * frequency
    np.testing.assert_allclose(got.qdot, amplitude * w * np.cos(arg), rtol=0, atol=1e-13)
    np.testing.assert_allclose(got.qddot, -amplitude * w**2 * np.sin(arg), rtol=0, atol=1e-12)
    # One time at a time (as a run asks) is the same row, bit for bit.
    for k in (0, 17, 40):
        assert all(np.array_equal(a, b[k]) for a, b in zip(ref(t[k]), got, strict=True))
    assert got.q.shape == (41, n)


# ------------------------------------------------------------------------- min_jerk

WAYPOINTS = [[0.0, 1.0, -0.5], [0.6, 1.0, 0.5], [0.2, -0.4, 0.5]]
TIMES = [0.5, 1.5, 2.0]


def test_min_jerk_passes_its_waypoints_at_rest_and_halfway_at_mid_segment() -> None:
    ref = make_reference(load_scenario({**CHAIN_BASE, "reference": {
        "kind": "min_jerk", "waypoints": WAYPOINTS, "times": TIMES}}).reference)
    assert isinstance(ref, MinJerk)
    at = ref.at(np.array(TIMES))
    np.testing.assert_array_equal(at.q, WAYPOINTS)
    np.testing.assert_array_equal(at.qdot, 0.0)
    np.testing.assert_array_equal(at.qddot, 0.0)
    points = np.array(WAYPOINTS)
    mid = ref.at(np.array([1.0, 1.75]))
    np.testing.assert_allclose(mid.q, (points[:-1] + points[1:]) / 2, rtol=0, atol=1e-15)
    # Peak speed at mid-segment: 15/8 Δ/T (the quintic's derivative at τ = 1/2).
    np.testing.assert_allclose(mid.qdot, 15 / 8 * np.diff(points, axis=0)
                               / np.diff(TIMES)[:, None], rtol=1e-14, atol=1e-15)
    # Held at rest outside [times[0], times[-1]].
    held = ref.at(np.array([0.0, 0.3, 2.0001, 7.0]))
    np.testing.assert_array_equal(held.q, [points[0], points[0], points[-1], points[-1]])
    np.testing.assert_array_equal(held.qdot, 0.0)
    np.testing.assert_array_equal(held.qddot, 0.0)


def test_min_jerk_derivatives_are_those_of_its_position() -> None:
    ref = MinJerk(WAYPOINTS, TIMES)
    t = np.linspace(0.51, 1.99, 60)
    t = t[np.abs(t - 1.5) > 1e-3]  # the waypoint joins two quintics
    dq, dqdot = finite_differences(ref, t)
    at = ref.at(t)
    np.testing.assert_allclose(at.qdot, dq, rtol=0, atol=1e-8)
    np.testing.assert_allclose(at.qddot, dqdot, rtol=0, atol=1e-6)
    assert np.abs(at.qddot).max() > 1.0  # not all zero


def test_min_jerk_waypoint_as_one_number_applies_to_every_joint() -> None:
    sc = load_scenario({**CHAIN_BASE, "reference": {
        "kind": "min_jerk", "waypoints": [0.0, [0.1, 0.2, 0.3]], "times": [0, 1]}})
    assert sc.reference.waypoints == [(0.0, 0.0, 0.0), (0.1, 0.2, 0.3)]


@pytest.mark.parametrize("reference, where, message", [
    ({"waypoints": [[0, 0, 0], [1, 1, 1]], "times": [0, 1, 2]}, "reference.times",
     "3 times for 2 waypoints: give one time per waypoint"),
    ({"waypoints": [[0, 0, 0], [1, 1, 1], [0, 0, 0]], "times": [0, 1, 1]}, "reference.times.2",
     "must be after times.1 (1.0), got 1.0: times must increase"),
    ({"waypoints": [[0, 0, 0], [1, 1, 1]], "times": [-0.5, 1]}, "reference.times.0",
     "must be >= 0, got -0.5"),
    ({"waypoints": [[0, 0, 0], [1, 1]], "times": [0, 1]}, "reference.waypoints.1",
     "2 values given, the plant has 3 joints (joint1, joint2, joint3)"),
    ({"waypoints": [[0, 0, 0]], "times": [0]}, "reference.waypoints",
     "must have at least 2 items"),
    ({"times": [0, 1]}, "reference.waypoints", "missing required key"),
])
def test_a_bad_min_jerk_is_one_line_at_its_key(tmp_path: Path, reference: dict, where: str,
                                               message: str) -> None:
    path = write(tmp_path, {**CHAIN_BASE, "reference": {"kind": "min_jerk", **reference}})
    with pytest.raises(UserError) as err:
        load_scenario(path)
    assert err.value.key == where and message in err.value.message
    assert err.value.line is not None and "\n" not in str(err.value)


# ------------------------------------------------------------------------------ csv


def table(path: Path, t: np.ndarray, columns: dict[str, np.ndarray]) -> Path:
    """A reference table at ``path``: t, then the named columns."""
    rows = [",".join(["t", *columns])]
    rows += [",".join(repr(float(v)) for v in (t[k], *(c[k] for c in columns.values())))
             for k in range(len(t))]
    path.write_text("\n".join(rows) + "\n")
    return path


def csv_scenario(tmp_path: Path, **reference) -> Path:
    return write(tmp_path, {**CHAIN_BASE, "reference": {"kind": "csv", "file": "path.csv",
                                                        **reference}})


def test_csv_reproduces_a_cubic_exactly_and_a_sine_closely(tmp_path: Path) -> None:
    t = np.linspace(0.0, 2.0, 21)
    cubic = lambda x: 0.3 * x**3 - x**2 + 0.5 * x - 0.2  # noqa: E731
    # Columns in another order than the plant's joints: matched by name.
    table(tmp_path / "path.csv", t, {"joint3": np.sin(np.pi * t), "joint1": cubic(t),
                                     "joint2": np.zeros_like(t)})
    ref = make_reference(load_scenario(csv_scenario(tmp_path)).reference)
    assert isinstance(ref, Tabulated)
    x = np.linspace(0.0, 2.0, 401)
    at = ref.at(x)
    np.testing.assert_allclose(at.q[:, 0], cubic(x), rtol=0, atol=1e-13)
    np.testing.assert_allclose(at.qdot[:, 0], 0.9 * x**2 - 2 * x + 0.5, rtol=0, atol=1e-12)
    np.testing.assert_allclose(at.qddot[:, 0], 1.8 * x - 2, rtol=0, atol=1e-11)
    # A sine sampled every 0.1 s: the spline's error is O(h⁴) inside, larger at the ends.
    assert np.abs(at.q[:, 2] - np.sin(np.pi * x)).max() < 2e-4
    inner = (x > 0.3) & (x < 1.7)
    assert np.abs(at.qdot[inner, 2] - np.pi * np.cos(np.pi * x[inner])).max() < 2e-3
    np.testing.assert_array_equal(at.q[:, 1], 0.0)
    # Away from the rows, where q̈_d has a kink (the spline's third derivative jumps).
    between = x[np.abs(x - np.round(x, 1)) > 1e-3]
    dq, dqdot = finite_differences(ref, between)
    np.testing.assert_allclose(ref.at(between).qdot, dq, rtol=0, atol=1e-8)
    np.testing.assert_allclose(ref.at(between).qddot, dqdot, rtol=0, atol=1e-6)


def test_csv_holds_its_first_and_last_rows_at_rest_outside_its_span(tmp_path: Path) -> None:
    t = np.array([0.5, 1.0, 1.5, 2.5])
    q = np.array([0.1, 0.4, 0.2, -0.3])
    table(tmp_path / "path.csv", t, {"joint1": q, "joint2": 2 * q, "joint3": -q})
    ref = make_reference(load_scenario(csv_scenario(tmp_path)).reference)
    held = ref.at(np.array([0.0, 0.49, 2.51, 10.0]))
    np.testing.assert_array_equal(held.q[:, 0], [0.1, 0.1, -0.3, -0.3])
    np.testing.assert_array_equal(held.q[:, 1], [0.2, 0.2, -0.6, -0.6])
    np.testing.assert_array_equal(held.qdot, 0.0)
    np.testing.assert_array_equal(held.qddot, 0.0)
    np.testing.assert_array_equal(ref.at(t).q[:, 2], -q)  # through every row
    assert ref(0.75).qdot[0] != 0.0  # moving inside


def test_csv_content_is_in_the_resolved_scenario(tmp_path: Path) -> None:
    path = table(tmp_path / "path.csv", np.array([0.0, 1.0]),
                 {"joint1": np.zeros(2), "joint2": np.ones(2), "joint3": np.ones(2)})
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    scenario = csv_scenario(tmp_path)
    resolved = load_scenario(scenario).resolved()["reference"]
    assert resolved == {"kind": "csv", "file": "path.csv", "sha256": digest}
    # The resolved scenario loads again while the file is the same, not once it changed.
    again = write(tmp_path, {**CHAIN_BASE, "reference": resolved}, "again.yaml")
    assert load_scenario(again).reference.sha256 == digest
    path.write_text(path.read_text().replace("1.0,0.0", "1.0,0.5"))
    with pytest.raises(UserError) as err:
        load_scenario(again)
    assert err.value.key == "reference.sha256"
    assert "it is not the file this scenario names" in err.value.message


def test_csv_path_given_by_an_override_is_relative_to_the_working_directory(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "tables").mkdir()
    table(tmp_path / "tables" / "other.csv", np.array([0.0, 1.0]),
          {"joint1": np.zeros(2), "joint2": np.ones(2), "joint3": np.ones(2)})
    scenario = write(tmp_path / "tables", {**CHAIN_BASE, "reference": {"kind": "constant"}})
    monkeypatch.chdir(tmp_path)
    sc = load_scenario(scenario, ["reference={kind: csv, file: tables/other.csv}"])
    np.testing.assert_array_equal(sc.reference.table[1][:, 1], [1.0, 1.0])


def line_of(scenario: Path, key: str = "file") -> int:
    """The line of ``key:`` in ``scenario``."""
    return next(k for k, line in enumerate(scenario.read_text().splitlines(), start=1)
                if line.strip().startswith(f"{key}:"))


GOOD = "t,joint1,joint2,joint3\n0,0,0,0\n1,1,1,1\n"
#: A cell longer than the csv module reads (its field size limit is 131072 characters).
BIG_FIELD = GOOD + f"2,{'1' * 131073},1,1\n"


@pytest.mark.parametrize("text, message", [
    ("time,joint1,joint2,joint3\n0,0,0,0\n1,1,1,1\n",
     ":1: the header must be t, then one column per joint (joint1, joint2, joint3), got "
     "time, joint1, joint2, joint3"),
    ("t,joint1,joint2,elbow\n0,0,0,0\n1,1,1,1\n",
     ":1: column 4 'elbow' is not a joint of the plant (joint1, joint2, joint3)"),
    ("t,joint1,joint2,joint2\n0,0,0,0\n1,1,1,1\n",
     ":1: column 4 names joint 'joint2' a second time"),
    ("t,joint1,joint3\n0,0,0\n1,1,1\n",
     ":1: no column for joint 'joint2' (the header is t, joint1, joint3)"),
    (GOOD + "2,1,x,1\n", ":4: column 'joint2': not a number, got 'x'"),
    (GOOD + "2,1,nan,1\n", ":4: column 'joint2': must be finite, got 'nan'"),
    (GOOD + "2,1,1\n", ":4: 3 values, the header has 4 columns"),
    (GOOD + "1,2,2,2\n", ":4: t = 1 is not after the previous row's 1: t must increase"),
    ("t,joint1,joint2,joint3\n0,0,0,0\n", ": 1 data rows, at least 2 are needed"),
    ("", ":1: the header must be t, then one column per joint (joint1, joint2, joint3), "
     "got nothing"),
    # As min_jerk's times: a run starts at t = 0.
    ("t,joint1,joint2,joint3\n-1,0,0,0\n1,1,1,1\n",
     ":2: t must be >= 0 (a run starts at t = 0), got '-1'"),
    # A cell the csv module refuses to read.
    (BIG_FIELD,
     ":4: not a CSV table: field larger than field limit (131072)"),
])
def test_a_bad_csv_is_one_line_naming_the_file_and_row(tmp_path: Path, text: str,
                                                      message: str) -> None:
    (tmp_path / "path.csv").write_text(text)
    scenario = csv_scenario(tmp_path)
    with pytest.raises(UserError) as err:
        load_scenario(scenario)
    assert err.value.key == "reference.file"
    assert err.value.message == f"{tmp_path / 'path.csv'}{message}"
    assert str(err.value).startswith(f"{scenario}:{line_of(scenario)}: reference.file: ")


def test_a_missing_or_unreadable_csv_is_one_line(tmp_path: Path) -> None:
    scenario = csv_scenario(tmp_path)
    with pytest.raises(UserError) as err:
        load_scenario(scenario)
    assert str(err.value) == (f"{scenario}:{line_of(scenario)}: reference.file: no such CSV file "
                              f"'{tmp_path / 'path.csv'}'")
    (tmp_path / "path.csv").mkdir()
    with pytest.raises(UserError) as err:
        load_scenario(scenario)
    assert err.value.message.startswith("cannot read the CSV file: ")
    (tmp_path / "path.csv").rmdir()
    (tmp_path / "path.csv").write_bytes(b"t,joint1,joint2,joint3\n0,\xff,0,0\n")
    with pytest.raises(UserError) as err:
        load_scenario(scenario)
    assert err.value.message == (f"{tmp_path / 'path.csv'}: not UTF-8 text (invalid start "
                                 "byte at byte 25)")


def test_bad_references_through_the_cli_exit_2_with_one_line(tmp_path: Path) -> None:
    (tmp_path / "path.csv").write_text(GOOD + "2,1,x,1\n")
    bad_csv = csv_scenario(tmp_path)
    bad_times = write(tmp_path, {**CHAIN_BASE, "reference": {
        "kind": "min_jerk", "waypoints": [0, 1], "times": [1, 0]}}, "times.yaml")
    outside = write(tmp_path, {**JACO_BASE, "reference": {
        "kind": "sinusoid", "offset": HOME, "amplitude": [0, 2, 0, 0, 0, 0]}}, "range.yaml")
    for path, text in ((bad_csv, "column 'joint2': not a number"),
                       (bad_times, "reference.times.1: must be after times.0"),
                       (outside, "reference: joint_2 reaches")):
        code, _, stderr = cli("run", path, "--out", tmp_path / "out")
        assert code == 2 and stderr.count("\n") == 1 and text in stderr, stderr
        assert stderr.startswith(f"fsmc-mj: error: {path}:") and "Traceback" not in stderr
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------- range check


def test_a_reference_leaving_a_joint_range_is_refused_naming_the_joint(tmp_path: Path) -> None:
    # joint_2's range is [0.820305, 5.462881]: 2.356 − 1.6 = 0.756 at the sine's trough,
    # first below 0.820305 where sin(2π · 0.5 t) < −0.96, at t = 1.41 s (grid of 1 ms).
    path = write(tmp_path, {**JACO_BASE, "reference": {
        "kind": "sinusoid", "offset": HOME, "amplitude": [0, 1.6, 0, 0, 0, 0],
        "phase": 0.0, "frequency": 0.5}})
    with pytest.raises(UserError) as err:
        load_scenario(path)
    t = np.arange(2000) * 0.001
    q = HOME[1] + 1.6 * np.sin(np.pi * t)
    k = np.flatnonzero(q < 0.820305)[0]
    assert str(err.value) == (f"{path}:{line_of(path, 'reference')}: reference: joint_2 "
                              f"reaches {q[k]:.6g} rad at t = {t[k]:.6g} s, below its lower "
                              "limit 0.820305 rad")
    assert t[k] == pytest.approx(1.41, abs=0.01)
    # Upward, on joint_3 (upper limit 5.951573), by a min_jerk waypoint.
    above = {**JACO_BASE, "reference": {"kind": "min_jerk", "times": [0, 1],
                                        "waypoints": [HOME, [0, 2.4, 6.2, 0, 0, 0]]}}
    tau = np.arange(1000) * 0.001
    q3 = HOME[2] + (6.2 - HOME[2]) * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    k = np.flatnonzero(q3 > 5.951573)[0]
    with pytest.raises(UserError) as err:
        load_scenario(above)
    assert err.value.message == (f"joint_3 reaches {q3[k]:.6g} rad at t = {tau[k]:.6g} s, "
                                 "above its upper limit 5.95157 rad")


def test_unlimited_joints_and_the_run_s_own_grid_are_not_refused() -> None:
    # The chain's joints are unlimited: any amplitude loads.
    load_scenario({**CHAIN_BASE, "reference": {"kind": "sinusoid", "amplitude": 50.0}})
    # Joints 1, 4, 5 and 6 of the Jaco are unlimited; 2 and 3 stay inside.
    load_scenario({**JACO_BASE, "reference": {
        "kind": "sinusoid", "offset": HOME, "amplitude": [9, 1.5, 1.2, 9, 9, 9]}})
    # Outside the range only after the run's last sample (t = 1.999 s): not refused.
    step = {**JACO_BASE, "initial": {}, "reference": {
        "kind": "step", "initial": HOME, "final": [0, 0.5, 1.5, 0, 0, 0], "at": 2.0}}
    load_scenario(step)
    with pytest.raises(UserError, match=r"joint_2 reaches 0\.5 rad at t = 1\.999 s"):
        load_scenario({**step, "reference": {**step["reference"], "at": 1.999}})


# -------------------------------------------------------------------- time at limit

#: Two links in a horizontal plane (no gravity), the first with a stop at ±0.5 rad.
STOP_ARM = """<mujoco model="stop">
  <compiler angle="radian"/>
  <option gravity="0 0 0"/>
  <worldbody>
    <body name="link1">
      <joint name="hinge1" type="hinge" axis="0 0 1" limited="true" range="-0.5 0.5"/>
      <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.02" mass="1"/>
      <body name="link2" pos="0.5 0 0">
        <joint name="hinge2" type="hinge" axis="0 0 1"/>
        <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.02" mass="1"/>
        <site name="tip" pos="0.5 0 0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_time_at_limit_is_the_time_a_joint_is_held_against_its_stop(tmp_path: Path) -> None:
    (tmp_path / "stop.xml").write_text(STOP_ARM)
    free = {"name": "stop", "duration": 2.0, "plant": {"model": str(tmp_path / "stop.xml")},
            "reference": {"kind": "constant"}, "controller": {"kind": "pd",
                                                             "model": {"kind": "mujoco"}}}
    # From t = 0.5 s the motor of hinge1 is lost and 20 N·m push it into its stop at 0.5.
    pushed = {**free, "faults": [{"joint": "hinge1", "kind": "float", "start": 0.5}],
              "disturbance": {"kind": "step", "value": [20.0, 0.0], "at": 0.5}}
    result = simulate(load_scenario(pushed))
    q = result.q[:, 0]
    hit = result.t[np.argmax(q >= 0.5)]
    at = result.metrics["hinge1"]["time_at_limit"]
    # Held from the hit to the end: every sample after it is at (beyond) the stop.
    # The soft stop lets the joint in by a few hundredths of a radian at impact.
    assert np.all(q[result.t >= hit] >= 0.5) and q.max() < 0.6
    assert at == pytest.approx(2.0 - hit, abs=1e-9)
    assert 0.5 < hit < 1.0 and at > 1.0
    assert result.metrics["hinge2"]["time_at_limit"] == 0.0  # unlimited
    assert simulate(load_scenario(free)).metrics["hinge1"]["time_at_limit"] == 0.0

    # In the log (`fsmc-mj info`) and a sweep's table, as every per-joint metric.
    scenario = write(tmp_path, pushed, "pushed.yaml")
    assert cli("run", scenario, "--out", tmp_path / "logs")[0] == 0
    (log,) = (tmp_path / "logs").glob("*.mcap")
    code, stdout, _ = cli("info", log)
    row = next(line.split("│") for line in stdout.splitlines()
               if line.startswith("│ time_at_limit "))
    assert code == 0 and [cell.strip() for cell in row[2:4]] == [format_value(at), "0"]
    spec = tmp_path / "sweep.yaml"
    spec.write_text(yaml.safe_dump({"base": str(scenario), "axes": [
        {"key": "disturbance.value", "values": [[0.0, 0.0], [20.0, 0.0]]}]}))
    rows = list(csv.DictReader(run_sweep(spec, out_dir=tmp_path / "sweep", workers=1).open()))
    assert sorted(float(r["hinge1.time_at_limit"]) for r in rows) == [0.0, at]


# ------------------------------------------------------- csv module, digests, finiteness

def test_a_csv_the_csv_module_refuses_is_one_line_wherever_it_is_named(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "big.csv").write_text(BIG_FIELD)
    (tmp_path / "path.csv").write_text(GOOD)
    scenario = csv_scenario(tmp_path)
    message = f"{tmp_path / 'big.csv'}:4: not a CSV table: field larger than field limit (131072)"
    monkeypatch.chdir(tmp_path)
    with pytest.raises(UserError) as err:
        load_scenario(scenario, ["reference.file=big.csv"])
    assert str(err.value) == f"--set reference.file=big.csv: {message}"
    code, _, stderr = cli("validate", scenario, "--set", "reference.file=big.csv")
    assert (code, stderr) == (2, f"fsmc-mj: error: --set reference.file=big.csv: {message}\n")
    spec = tmp_path / "sweep.yaml"
    spec.write_text(yaml.safe_dump({"base": str(scenario), "axes": [
        {"key": "reference.file", "values": ["path.csv", "big.csv"]}]}))
    with pytest.raises(UserError) as err:
        run_sweep(spec, out_dir=tmp_path / "out")
    assert str(err.value) == (f'{spec}:5: axes.0.values.1: reference.file="big.csv": '
                              f'reference.file: {message}')
    assert not (tmp_path / "out").exists()


def test_a_csv_with_cr_line_ends_reads_as_with_lf(tmp_path: Path) -> None:
    rows = "t,joint1,joint2,joint3\n0,0,0.5,0\n1,1,1,1\n2,0,0,0.25\n"
    tables = []
    for end in ("\n", "\r\n", "\r"):
        (tmp_path / "path.csv").write_bytes(rows.replace("\n", end).encode())
        tables.append(load_scenario(csv_scenario(tmp_path)).reference.table)
    for times, values in tables:
        np.testing.assert_array_equal(times, [0.0, 1.0, 2.0])
        np.testing.assert_array_equal(values, [[0, 0.5, 0], [1, 1, 1], [0, 0, 0.25]])


def test_a_sha256_is_hex_of_either_case_else_refused_as_malformed(tmp_path: Path) -> None:
    path = table(tmp_path / "path.csv", np.array([0.0, 1.0]),
                 {"joint1": np.zeros(2), "joint2": np.ones(2), "joint3": np.ones(2)})
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    upper = load_scenario(csv_scenario(tmp_path, sha256=digest.upper()))
    assert upper.reference.sha256 == digest
    for bad in ("abc", "g" * 64, digest + "0"):
        with pytest.raises(UserError) as err:
            load_scenario(csv_scenario(tmp_path, sha256=bad))
        assert err.value.key == "reference.sha256"
        assert err.value.message == f"not a SHA-256 hex digest (64 hex digits), got {bad!r}"


#: References that are not finite on the run's grid: q_d, q̇_d or q̈_d, on the chain's
#: unlimited joints (the check covers every joint); where and what the message says.
NOT_FINITE = [
    ({"kind": "sinusoid", "frequency": 1e308}, "reference",
     "joint1: the reference's position q_d is nan at t = 0 s: it must be finite"),
    ({"kind": "min_jerk", "waypoints": [[0, 0, 0], [1, 1, 1]], "times": [0, 5e-324]},
     "reference", "joint1: the reference's acceleration q̈_d is nan at t = 0 s: it must be "
     "finite"),
    ({"kind": "min_jerk", "waypoints": [[0, 0, 0], [0, 1e308, -1e308]], "times": [0, 0.5]},
     "reference", "joint2: the reference's velocity q̇_d is nan at t = 0 s: it must be finite"),
    ({"kind": "csv", "file": "tiny.csv"}, "reference.file",
     "joint1: the reference's velocity q̇_d is nan at t = 0 s: it must be finite"),
]


@pytest.mark.parametrize("reference, where, message", NOT_FINITE)
def test_a_reference_that_is_not_finite_is_refused_without_a_numpy_warning(
        tmp_path: Path, reference: dict, where: str, message: str) -> None:
    # Rows 1e-300 s apart: the spline's slopes overflow.
    (tmp_path / "tiny.csv").write_text("t,joint1,joint2,joint3\n0,0,0,0\n1e-300,1,1,1\n"
                                       "1,1,1,1\n")
    path = write(tmp_path, {**CHAIN_BASE, "reference": reference})
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy overflow warning fails the test
        with pytest.raises(UserError) as err:
            load_scenario(path)
    assert (err.value.key, err.value.message) == (where, message)
    line = line_of(path, where.rpartition(".")[2])
    assert str(err.value) == f"{path}:{line}: {where}: {message}"


def test_a_reference_made_not_finite_by_an_override_is_blamed_on_it(tmp_path: Path) -> None:
    sine = write(tmp_path, {**CHAIN_BASE, "reference": {"kind": "sinusoid"}})
    with pytest.raises(UserError) as err:
        load_scenario(sine, ["reference.frequency=1e308"])
    assert str(err.value) == (f"--set reference.frequency=1e308: reference: joint1: the "
                              "reference's position q_d is nan at t = 0 s: it must be finite "
                              f"({sine}:{line_of(sine, 'reference')})")
    # Finite until t = 69.9 s, many chunks of samples in: every sample is checked.
    late = {**CHAIN_BASE, "duration": 70.0, "reference": {
        "kind": "min_jerk", "waypoints": [[0, 0, 0], [0, 0, 0], [0, 0, 1e307]],
        "times": [0, 69.9, 69.95]}}
    with pytest.raises(UserError) as err:
        load_scenario(late)
    assert err.value.message == ("joint3: the reference's velocity q̇_d is nan at t = 69.9 s: "
                                 "it must be finite")


def test_a_min_jerk_segment_too_long_to_square_is_at_rest_without_a_warning() -> None:
    ref = MinJerk([[0.0], [1.0]], [0.0, 1e308])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        at = ref.at(np.array([0.0, 1.0, 1e300]))
    np.testing.assert_array_equal(at.qddot, 0.0)
    assert np.isfinite(at.q).all() and np.isfinite(at.qdot).all()


def test_a_slide_joint_s_range_is_in_metres(tmp_path: Path) -> None:
    (tmp_path / "slide.xml").write_text(
        '<mujoco><worldbody><body name="cart"><joint name="rail" type="slide" axis="1 0 0" '
        'range="-0.5 0.5"/><geom size="0.1" mass="1"/></body></worldbody>'
        '<actuator><motor joint="rail"/></actuator></mujoco>')
    base = {"name": "s", "duration": 1.0, "plant": {"model": str(tmp_path / "slide.xml")},
            "controller": {"kind": "pd", "model": {"kind": "mujoco"}}}
    with pytest.raises(UserError) as err:
        load_scenario({**base, "reference": {"kind": "constant", "value": 0.6}})
    assert err.value.message == ("rail reaches 0.6 m at t = 0 s, above its upper limit "
                                 "0.5 m")
    with pytest.raises(UserError) as err:
        load_scenario({**base, "initial": {"q": -0.7}})
    assert err.value.message == "joint 'rail' starts at -0.7 m, outside its range [-0.5, 0.5] m"


def test_the_range_message_shows_value_and_limit_apart() -> None:
    # joint_2's upper limit is 5.46288: 5.462881 reads 5.46288 to 6 digits as well.
    with pytest.raises(UserError) as err:
        load_scenario({**JACO_BASE, "initial": {}, "reference": {
            "kind": "constant", "value": [0, 5.462881, 1.5708, 0, 0, 0]}})
    assert err.value.message == ("joint_2 reaches 5.462881 rad at t = 0 s, above its upper "
                                 "limit 5.46288 rad")


def jaco_table(path: Path, low: float) -> Path:
    """A Jaco table at ``path`` whose joint_2 goes from its home down to ``low``."""
    t = np.array([0.0, 0.5, 1.0])
    columns = {name: np.full(3, q) for name, q in zip(JACO, HOME, strict=True)}
    columns["joint_2"] = np.array([HOME[1], low, HOME[1]])
    return table(path, t, columns)


def test_a_table_leaving_a_range_is_blamed_on_the_override_that_named_it(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    jaco_table(tmp_path / "over.csv", 0.7)
    jaco_table(tmp_path / "over2.csv", 0.6)
    scenario = write(tmp_path, {**JACO_BASE, "initial": {}, "reference": {
        "kind": "csv", "file": "over.csv"}})
    # The scenario as written leaves the range too: the table named is to blame.
    with pytest.raises(UserError) as err:
        load_scenario(scenario)
    assert err.value.key == "reference.file"
    assert err.value.message.startswith("joint_2 reaches ")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(UserError) as err:
        load_scenario(scenario, ["reference.file=over2.csv"])
    assert str(err.value).startswith("--set reference.file=over2.csv: joint_2 reaches ")


def test_a_sweep_point_leaving_a_range_names_the_key_once(tmp_path: Path) -> None:
    scenario = write(tmp_path, {**JACO_BASE, "reference": {"kind": "sinusoid", "offset": HOME,
                                                           "amplitude": 0.0}})
    spec = tmp_path / "sweep.yaml"
    spec.write_text(yaml.safe_dump({"base": str(scenario), "axes": [
        {"key": "reference.offset.1", "values": [2.0, 0.5]}]}))
    with pytest.raises(UserError) as err:
        run_sweep(spec, out_dir=tmp_path / "out")
    assert str(err.value) == (
        f"{spec}:5: axes.0.values.1: reference.offset.1=0.5: reference: joint_2 reaches 0.5 "
        f"rad at t = 0 s, below its lower limit 0.820305 rad ({scenario}:"
        f"{line_of(scenario, 'reference')})")
