"""Every MuJoCo warning is a divergence, in `simulate`, the batched engine and the
environment alike, and a controller must be built for the scenario's control period."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from fsmc_mj import load_scenario, simulate
from fsmc_mj.core.batch import physics_key, simulate_batch
from fsmc_mj.core.controllers import FSMC, PD, Command, Controller, make_controller
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.period import divergence
from fsmc_mj.env import make_env, policy_from
from fsmc_mj.recorders.mcap_log import McapRecorder, load_log
from tests.conftest import SCENARIOS, base_scenario
from tests.test_reliability import assert_consistent_log, cli, same_bits, sets

CDF = SCENARIOS / "paper" / "cdf_50.yaml"
SHORT = ["duration=0.5", "metrics.steady_state_from=0.2"]
#: Control period 1 ms of ten 0.1 ms physics steps: warnings between substeps.
SUBSTEPS = ["timestep=0.0001", "control_period=0.001"]

#: Scenarios MuJoCo warns about, and the warning each one ends with. Before, each of the
#: first three ended `ok`: MuJoCo zeroed the control, or reset the state, and went on.
WARNED = {
    "huge PD gains (bad ctrl)": (["controller={kind: pd, kp: 1.0e+300, kd: 1.0e+300}"],
                                 "mjWARN_BADCTRL", 0.001),
    "huge initial angle (bad qpos, reset)": (["initial.q=[1.0e+11, 0.0]"],
                                             "mjWARN_BADQPOS", 0.001),
    "huge initial speed (bad qvel, reset)": (["initial.qdot=[0.0, 1.0e+11]"],
                                             "mjWARN_BADQVEL", 0.001),
    # A reset at the first of ten substeps, at t = 0.25 s: the state and the time restart
    # there, and the nine substeps after it run on healthily.
    "offset of 1e15 N·m from 0.25 s (bad qacc, reset mid-period)": (
        [*SUBSTEPS, "controller.kind=pd",
         "faults=[{joint: joint2, kind: offset, value: 1.0e+15, start: 0.25}]"],
        "mjWARN_BADQACC", 0.251),
}


def warned(case: str) -> list[str]:
    return [*SHORT, *WARNED[case][0]]


@pytest.mark.parametrize("case", WARNED)
def test_a_mujoco_warning_ends_the_run_diverged(case: str) -> None:
    _, name, when = WARNED[case]
    result = simulate(load_scenario(CDF, warned(case)))
    assert result.status == "diverged" and result.status_time == pytest.approx(when)
    index = getattr(mujoco.mjtWarning, name)
    assert result.status_reason.startswith(f"MuJoCo warning {name}: ")
    assert mujoco.mju_warningText(index, 0 if "QVEL" not in name else 1) in \
        result.status_reason
    assert len(result) == round(when / 0.001)  # the sample that led there is kept


class Constant(Controller):
    """A user controller that commands the same torque every period."""

    def __init__(self, period: float, tau: list[float]) -> None:
        super().__init__(period)
        self.tau = np.array(tau)

    def compute(self, t, q, qdot, ref) -> Command:
        return Command(self.tau.copy(), np.zeros(2))


def test_a_custom_controller_s_huge_torque_ends_the_run_diverged(tmp_path: Path) -> None:
    scenario = load_scenario(CDF, [*SHORT, "faults=[]"])
    recorder = McapRecorder(tmp_path)
    result = simulate(scenario, recorders=[recorder], controller=Constant(0.001, [1e20, 0.0]))
    assert (result.status, result.status_time) == ("diverged", 0.001)
    assert "mjWARN_BADCTRL" in result.status_reason and "ACTUATOR 0" in result.status_reason
    assert result.tau_cmd[0, 0] == 1e20 and result.tau_applied[0, 0] == 0.0  # MuJoCo's zero
    loaded = assert_consistent_log(recorder.path)
    assert (loaded.status, loaded.status_reason) == ("diverged", result.status_reason)
    assert same_bits(loaded, result)


def test_the_counters_of_one_period_are_enough() -> None:
    # A reset zeroes every counter, then counts its own: after the bad control zeroed by
    # MuJoCo, a bad velocity resets the state. A comparison of counter sums (4 before,
    # 1 after) would miss it; the counters are zero while a run is healthy, so any
    # count above zero is the warning of this period.
    model = mujoco.MjModel.from_xml_path(str(SCENARIOS.parent / "models" / "two_link.xml"))
    data = mujoco.MjData(model)
    counts, infos = data.warning.number, data.warning.lastinfo
    assert divergence(data.qpos, data.qvel, counts, infos, 100.0) == ""
    data.ctrl[:] = [1e20, 0.0]
    mujoco.mj_step(model, data)
    before = int(counts.sum())
    data.qvel[:] = [np.nan, 0.0]
    mujoco.mj_step(model, data)
    assert int(counts.sum()) <= before and data.time == model.opt.timestep
    reason = divergence(data.qpos, data.qvel, counts, infos, 100.0)
    assert reason == ("MuJoCo warning mjWARN_BADQVEL: Nan, Inf or huge value in QVEL at "
                      "DOF 0. The simulation is unstable.")


def test_the_batch_ends_warned_runs_as_alone_and_the_others_go_on() -> None:
    overrides = [[], warned("huge PD gains (bad ctrl)"), ["controller.kind=smc"],
                 warned("huge initial speed (bad qvel, reset)"), ["controller.kind=pd"]]
    scenarios = [load_scenario(CDF, [*SHORT, *o]) for o in overrides]
    assert len({physics_key(s) for s in scenarios}) == 1  # one lockstep group
    # The reset mid-period, with healthy runs on ten substeps.
    substeps = [[*SUBSTEPS], warned("offset of 1e15 N·m from 0.25 s (bad qacc, reset "
                                    "mid-period)"), [*SUBSTEPS, "controller.kind=smc"]]
    scenarios += [load_scenario(CDF, [*SHORT, *o]) for o in substeps]
    batched = simulate_batch(scenarios)
    statuses = []
    for b, scenario in zip(batched, scenarios, strict=True):
        alone = simulate(scenario)
        assert (b.status, b.status_time, b.status_reason) == (
            alone.status, alone.status_time, alone.status_reason)
        assert same_bits(b, alone) and b.metrics == alone.metrics
        statuses.append(b.status)
    assert statuses == ["ok", "diverged", "ok", "diverged", "ok", "ok", "diverged", "ok"]
    assert "mjWARN_BADQACC" in batched[6].status_reason
    assert len(batched[0]) == len(batched[5]) == 500


def test_a_warning_ends_the_episode_as_the_run() -> None:
    doc = base_scenario(duration=0.5, controller={"kind": "pd", "kp": 1.0e300, "kd": 1.0e300})
    scenario = load_scenario(doc)
    env = make_env(scenario)
    policy = policy_from(make_controller(scenario.controller, scenario.period), scenario)
    step = env.reset()
    steps = 0
    while not step.last():
        step = env.step(policy(step))  # before: dm_control's PhysicsError
        steps += 1
    alone = simulate(scenario)
    assert (step.discount, steps) == (0.0, len(alone))
    assert (env.task.status, env.task.status_reason) == ("diverged", alone.status_reason)
    assert step.observation["t"][0] == alone.status_time
    step = env.step(policy(step))  # the next episode starts healthy
    assert step.first() and (env.task.status, env.task.status_reason) == ("ok", "")


def test_a_divergence_in_the_last_period_ends_the_episode_with_discount_zero() -> None:
    # The fault turns the step bad in the very last period: still a divergence.
    doc = base_scenario(duration=0.5, faults=[{"joint": "joint1", "kind": "offset",
                                                "value": 1.0e15, "start": 0.499}])
    scenario = load_scenario(doc)
    env = make_env(scenario)
    policy = policy_from(make_controller(scenario.controller, scenario.period), scenario)
    step = env.reset()
    while not step.last():
        step = env.step(policy(step))
    alone = simulate(scenario)
    assert alone.status == "diverged" and len(alone) == scenario.n_samples
    assert step.discount == 0.0 and env.task.status_reason == alone.status_reason


def test_a_warning_writes_no_mujoco_log_and_nothing_on_stderr(tmp_path: Path) -> None:
    # MuJoCo's default prints the warning and appends it to MUJOCO_LOG.TXT in the
    # working directory.
    case = "huge initial speed (bad qvel, reset)"
    proc = subprocess.run(
        [sys.executable, "-m", "fsmc_mj.cli", "run", str(CDF), "--out", str(tmp_path),
         "--json", *sets(warned(case))],
        cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and proc.stderr == "", proc.stderr
    row = json.loads(proc.stdout)[0]
    assert row["status"] == "diverged" and "mjWARN_BADQVEL" in row["status_reason"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [Path(row["log"]).name]
    assert load_log(Path(row["log"])).status_reason == row["status_reason"]


def test_the_cli_exits_1_with_a_valid_log(tmp_path: Path) -> None:
    case = "huge PD gains (bad ctrl)"
    code, out, err = cli("run", CDF, "--out", tmp_path, "--json", *sets(warned(case)))
    assert code == 1 and "Traceback" not in err, err
    row = json.loads(out)[0]
    assert (row["status"], row["status_time"]) == ("diverged", 0.001)
    loaded = assert_consistent_log(Path(row["log"]))
    assert loaded.status_reason == row["status_reason"]
    assert "mjWARN_BADCTRL" in row["status_reason"]


# ------------------------------------------------------------------ control period


@pytest.mark.parametrize("controller", [FSMC(0.01), PD(0.002), Constant(0.0005, [0.0, 0.0])],
                         ids=["FSMC(0.01)", "PD(0.002)", "user controller"])
def test_a_controller_for_another_period_is_refused(controller: Controller) -> None:
    scenario = load_scenario(CDF, SHORT)
    message = (f"cdf_50.yaml: timestep: the controller was built for a control period of "
               f"{controller.period:g} s, the scenario's is 0.001 s")
    with pytest.raises(UserError) as info:
        simulate(scenario, controller=controller)
    assert str(info.value).endswith(message) and "\n" not in str(info.value)
    with pytest.raises(UserError) as info:
        policy_from(controller, scenario)
    assert str(info.value).endswith(message)
    with_period = load_scenario(CDF, [*SHORT, *SUBSTEPS[:1], "control_period=0.002"])
    if controller.period != 0.002:
        with pytest.raises(UserError, match="control_period: the controller was built"):
            simulate(with_period, controller=controller)


def test_a_controller_for_the_scenario_s_period_runs() -> None:
    scenario = load_scenario(CDF, [*SHORT, "controller.kind=pd"])
    mine = simulate(scenario, controller=make_controller(scenario.controller, 0.001))
    assert mine.status == "ok" and same_bits(mine, simulate(scenario))
