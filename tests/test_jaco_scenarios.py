"""The shipped Kinova Jaco scenarios (scenarios/jaco/): by name, within the real arm's
speed and torque limits, tracking under every law, each fault where it should be."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import yaml

from fsmc_mj import load_scenario, simulate
from fsmc_mj.core import shipped
from fsmc_mj.core.batch import simulate_batch
from fsmc_mj.core.plant import build_model
from fsmc_mj.core.references import make_reference
from fsmc_mj.sweep import run_sweep
from tests.conftest import cli
from tests.test_jaco import contacts

FAULTY = ("jaco/gain50_joint2", "jaco/stuck_joint5", "jaco/offset_joint3")
NAMES = ("jaco/healthy", *FAULTY)

#: The real arm's joint speed limits, rad/s: 36°/s on joints 1-3, 48°/s on joints 4-6,
#: the ctrlrange dm_control's entities/manipulators/kinova/jaco_arm.py gives its velocity
#: actuators (importing it would import dm_control's renderer).
SPEED_LIMIT = np.deg2rad([36.0] * 3 + [48.0] * 3)

#: Max steady error of the healthy arm per law, rad: what the joints' unmodelled friction
#: loss leaves (measured 4.1e-3, 4.1e-4 and 1.25e-3, docs/model.md).
HEALTHY_ERROR = {"fsmc": 5e-3, "smc": 6e-4, "pd": 1.5e-3}


def test_every_jaco_scenario_loads_by_name_and_runs_on_the_cli(tmp_path) -> None:
    listed = {e.name for e in shipped.entries("scenario") if e.name.startswith("jaco/")}
    assert listed == set(NAMES)
    for name in NAMES:
        sc = load_scenario(name)
        assert sc.source_path == shipped.path("scenarios", f"{name}.yaml")
        assert sc.joint_names == tuple(f"joint_{i}" for i in range(1, 7))
        assert sc.controller.kind == "fsmc" and sc.controller.model.kind == "mujoco"
        assert sc.description and sc.duration <= 5.0
        assert all(f.start >= 1.0 for f in sc.faults) and len(sc.faults) == (name in FAULTY)
    code, _, err = cli("validate", *NAMES, "--set", "controller.kind=smc")
    assert code == 0, err
    code, _, err = cli("validate", *NAMES, "--set", "controller.kind=pd")
    assert code == 0, err


@pytest.mark.parametrize("name", NAMES)
def test_the_reference_keeps_below_the_real_arm_s_speed_limits_and_in_range(name) -> None:
    sc = load_scenario(name)
    reference = make_reference(sc.reference)
    samples = [reference(t) for t in np.arange(0.0, sc.duration, 0.01)]
    speed = np.abs([r.qdot for r in samples]).max(axis=0)
    assert np.all(speed < SPEED_LIMIT) and speed.min() > 0.5 * SPEED_LIMIT.min()
    model = build_model(sc)
    q = np.array([r.q for r in samples])
    limited = model.jnt_limited.astype(bool)
    low, high = model.jnt_range[limited].T
    assert np.all((q[:, limited] > low) & (q[:, limited] < high))


@pytest.mark.parametrize("law", sorted(HEALTHY_ERROR))
def test_the_healthy_jaco_tracks_within_its_torque_limits_under_each_law(law) -> None:
    sc = load_scenario("jaco/healthy", [f"controller.kind={law}"])
    result = simulate(sc)
    assert result.status == "ok"
    errors = np.array([result.metrics[j]["max_steady_error"] for j in sc.joint_names])
    peaks = np.array([result.metrics[j]["peak_torque"] for j in sc.joint_names])
    assert np.all(errors < HEALTHY_ERROR[law])
    assert np.all(peaks < sc.plant.torque_limit)
    # No saturation: the applied torque is the command.
    np.testing.assert_array_equal(result.tau_applied, result.tau_cmd)
    assert contacts(sc, result.q[::200]) == [0] * 20


@pytest.fixture(scope="module")
def faulty() -> dict:
    """Each fault scenario's scenario and result, under its own FSMC."""
    return {name: (sc := load_scenario(name), simulate(sc)) for name in FAULTY}


@pytest.mark.parametrize("name", FAULTY)
def test_each_fault_switches_on_at_its_start_on_its_joint_only(faulty, name) -> None:
    sc, result = faulty[name]
    assert result.status == "ok"
    on = result.fault_active[:, 0]
    assert not on[result.t < sc.faults[0].start].any() and on[-1]
    assert result.t[on][0] == pytest.approx(sc.faults[0].start)
    joint = sc.joint_names.index(sc.faults[0].joint)
    others = np.arange(6) != joint
    # Before onset and on every other joint the motors are healthy.
    assert np.all(result.fault_gain[~on] == 1.0) and np.all(result.fault_offset[~on] == 0.0)
    assert np.all(result.fault_gain[:, others] == 1.0)
    assert np.all(result.fault_offset[:, others] == 0.0)
    assert contacts(sc, result.q[::200]) == [0] * 20


def test_the_gain_loss_halves_joint_2_s_torque(faulty) -> None:
    _, result = faulty["jaco/gain50_joint2"]
    on = result.fault_active[:, 0]
    assert np.all(result.fault_gain[on, 1] == 0.5)
    np.testing.assert_allclose(result.tau_applied[on, 1], 0.5 * result.tau_cmd[on, 1])
    # The FSMC raises its command to make up for it and keeps tracking.
    assert np.abs(result.tau_cmd[on, 1]).max() > 1.5 * np.abs(result.tau_cmd[~on, 1]).max()
    assert result.metrics["joint_2"]["max_steady_error"] < 0.03


def test_the_stuck_wrist_applies_its_last_torque_whatever_the_command(faulty) -> None:
    _, result = faulty["jaco/stuck_joint5"]
    on = result.fault_active[:, 0]
    onset = int(np.argmax(on))
    held = result.tau_applied[onset - 1, 4]
    assert np.all(result.tau_applied[on, 4] == held) and held != 0.0
    assert np.all(result.fault_gain[on, 4] == 0.0) and np.all(result.fault_offset[on, 4] == held)
    assert np.ptp(result.tau_cmd[on, 4]) > 1.0  # the controller's command keeps changing


def test_the_elbow_offset_is_30_percent_of_its_torque_limit(faulty) -> None:
    sc, result = faulty["jaco/offset_joint3"]
    on = result.fault_active[:, 0]
    offset = 0.3 * sc.plant.torque_limit[2]
    assert sc.faults[0].value == pytest.approx(offset)
    assert np.all(result.fault_offset[on, 2] == sc.faults[0].value)
    np.testing.assert_allclose(result.tau_applied[on, 2],
                               result.tau_cmd[on, 2] + sc.faults[0].value)
    # The FSMC cancels the offset: its command moves by about −T_off.
    assert result.tau_cmd[on, 2].mean() < result.tau_cmd[~on, 2].mean() - 0.5 * offset
    assert result.metrics["joint_3"]["max_steady_error"] < 0.03


def test_the_batched_engine_and_a_sweep_run_the_jaco_as_simulate_does(tmp_path) -> None:
    short = ["duration=2.5", "metrics.steady_state_from=1.0"]
    scenarios = [load_scenario(name, [*short, f"controller.kind={law}"])
                 for name in FAULTY for law in ("fsmc", "pd")]
    for batched, sc in zip(simulate_batch(scenarios), scenarios, strict=True):
        alone = simulate(sc)
        assert batched.equal_arrays(alone) and batched.metrics == alone.metrics
    spec = tmp_path / "jaco.yaml"
    spec.write_text(yaml.safe_dump({
        "base": str(shipped.path("scenarios", "jaco", "gain50_joint2.yaml")),
        "overrides": {"duration": 2.5},
        "axes": [{"key": "faults.0.value", "values": [0.3, 0.7]},
                 {"key": "controller.kind", "values": ["fsmc", "smc"]}]}))
    rows = list(csv.DictReader(run_sweep(spec, out_dir=tmp_path / "out", workers=1).open()))
    assert len(rows) == 4 and {r["status"] for r in rows} == {"ok"}
    assert all(f"joint_{i}.max_abs_error" in rows[0] for i in range(1, 7))
    run = simulate(load_scenario("jaco/gain50_joint2", ["duration=2.5", "faults.0.value=0.7",
                                                        "controller.kind=smc"]))
    row = next(r for r in rows if r["faults.0.value"] == "0.7" and r["controller.kind"] == "smc")
    assert float(row["joint_2.rmse"]) == run.metrics["joint_2"]["rmse"]
