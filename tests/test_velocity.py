"""Velocity estimation (``sensing.velocity``): the backward difference and its low-pass
against their equations, the first sample, the default left as it was, the schema's
lines, and simulate, the batched engine and the environment bit for bit alike."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsmc_mj import UserError, load_log, load_scenario, simulate
from fsmc_mj.core.batch import physics_key
from fsmc_mj.core.result import RunResult
from fsmc_mj.recorders.mcap_log import McapRecorder
from tests.test_period import CGF, LAWS, SHORT
from tests.test_sensing import engines_agree

DIFFERENCE = "sensing={velocity: difference}"
BIAS = "{joint: joint1, sensor: position, kind: bias, value: 0.05, start: 0.1}"


def run(*extra: str) -> RunResult:
    return simulate(load_scenario(CGF, [*SHORT, "controller.kind=pd", *extra]))


def test_difference_is_the_backward_difference_of_the_measured_angles() -> None:
    # Starting on the move: the first estimate is the true rate, not 0 nor a difference.
    r = run(DIFFERENCE, "initial.qdot=[0.5, -0.2]", f"faults=[{BIAS}]")
    np.testing.assert_array_equal(r.qdot_measured[0], [0.5, -0.2])
    np.testing.assert_array_equal(r.qdot_measured[1:],
                                  (r.q_measured[1:] - r.q_measured[:-1]) / 0.001)
    assert not np.array_equal(r.q_measured, r.q)  # the bias acts through the estimate:
    onset = int(np.flatnonzero(r.t >= 0.1 - 1e-9)[0])
    jump = r.qdot_measured[onset, 0] - (r.q[onset, 0] - r.q[onset - 1, 0]) / 0.001
    assert jump == pytest.approx(0.05 / 0.001, rel=1e-9)


@pytest.mark.parametrize("cutoff", [20.0, 100.0])
def test_filtered_is_the_low_pass_of_the_difference(cutoff: float) -> None:
    r = run(f"sensing={{velocity: filtered, cutoff: {cutoff}}}", "initial.qdot=[0.5, -0.2]")
    a = math.exp(-2.0 * math.pi * cutoff * 0.001)
    d = (r.q_measured[1:] - r.q_measured[:-1]) / 0.001
    expected = [r.qdot[0]]
    for dk in d:
        expected.append(a * expected[-1] + (1.0 - a) * dk)
    np.testing.assert_array_equal(r.qdot_measured, expected)
    np.testing.assert_array_equal(r.q_measured, r.q)
    # A lower cutoff lags more: the estimate is not the bare difference.
    assert np.abs(r.qdot_measured[1:] - d).max() > 1e-3


def test_the_default_is_the_rate_sensor_and_resolves_as_before() -> None:
    plain = load_scenario(CGF, SHORT)
    stated = load_scenario(CGF, [*SHORT, "sensing={velocity: sensor}"])
    assert "sensing" not in plain.resolved() and stated.resolved() == plain.resolved()
    r = simulate(stated)
    assert r.qdot_measured is r.qdot and r.equal_arrays(simulate(plain))
    estimated = load_scenario(CGF, [*SHORT, DIFFERENCE])
    assert estimated.resolved()["sensing"] == {"velocity": "difference", "cutoff": None}


MODES = {"difference": [DIFFERENCE],
         "filtered": ["sensing={velocity: filtered, cutoff: 30.0}"],
         "filtered_bias": ["sensing={velocity: filtered, cutoff: 30.0}", f"faults=[{BIAS}]"],
         "difference_when": [DIFFERENCE, "faults=[{joint: joint1, kind: gain, value: 0.5, "
                             "when: 'abs(qdotm1) > 0.2'}]"]}


def test_runs_that_differ_in_sensing_only_step_in_one_lockstep() -> None:
    keys = {physics_key(load_scenario(CGF, [*SHORT, *extra]))
            for extra in ([], *MODES.values())}
    assert len(keys) == 1


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("law", ["fsmc", "pd"])
def test_simulate_batch_and_environment_agree_bit_for_bit(law: str, mode: str) -> None:
    engines_agree(load_scenario(CGF, [*SHORT, *LAWS[law], *MODES[mode]]))


@pytest.mark.parametrize(("text", "line", "said"), [
    ("sensing: {velocity: filtered}\n", 3,
     "sensing.cutoff: velocity: filtered needs a cutoff, Hz"),
    ("sensing: {velocity: difference, cutoff: 10}\n", 3,
     "sensing.cutoff: a cutoff belongs to velocity: filtered, and velocity is 'difference'"),
    ("sensing: {velocity: filtered, cutoff: 0}\n", 3,
     "sensing.cutoff: must be greater than 0, got 0"),
    ("sensing: {velocity: observer}\n", 3, "sensing.velocity: must be 'sensor', "
     "'difference' or 'filtered', got 'observer'"),
    ("sensing: {velocity: difference}\nfaults:\n  - {joint: joint1, sensor: position, "
     "kind: bias, value: 0.1}\n  - {joint: joint2, sensor: velocity, kind: noise, "
     "std: 0.1}\n", 6, "faults.1.sensor: a velocity sensor fault needs sensing.velocity: "
     "sensor, and it is 'difference': the rates are estimated from the angles"),
])
def test_a_bad_sensing_section_is_one_line_at_its_key(tmp_path, text: str, line: int,
                                                      said: str) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(f"name: s\nduration: 0.1\n{text}")
    with pytest.raises(UserError) as info:
        load_scenario(path)
    assert str(info.value).startswith(f"{path}:{line}: {said}")
    assert "\n" not in str(info.value)


def test_estimated_rates_alone_are_logged_and_scored_beside_the_true_ones(tmp_path) -> None:
    # No sensor fault: the estimate still differs from the true rate, so the measured
    # state has its channel and the measured error its metrics.
    sc = load_scenario(CGF, [*SHORT, "controller.kind=pd", "faults=[]",
                             "sensing={velocity: filtered, cutoff: 20.0}"])
    assert sc.measured_apart and not load_scenario(CGF, SHORT).measured_apart
    recorder = McapRecorder(tmp_path)
    result = simulate(sc, recorders=[recorder])
    assert not np.array_equal(result.qdot_measured, result.qdot)
    assert "measured_rmse" in result.metrics["joint1"]
    back = load_log(recorder.path)
    assert back.equal_arrays(result)
    np.testing.assert_array_equal(back.qdot_measured, result.qdot_measured)
