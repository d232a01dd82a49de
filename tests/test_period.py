"""One control period: `simulate`, the batched engine and the dm_env environment give
the same arrays, bit for bit, for every law and fault kind, a diverging run included."""

from __future__ import annotations

import re

import numpy as np
import pytest

from fsmc_mj import load_scenario, simulate
from fsmc_mj.core.batch import simulate_batch
from fsmc_mj.core.controllers import PD, make_controller
from fsmc_mj.core.result import RunResult
from fsmc_mj.core.scenario import Scenario
from fsmc_mj.env import make_env, policy_from
from tests.conftest import SCENARIOS

CGF = SCENARIOS / "paper" / "cgf_60.yaml"
SHORT = ["duration=0.3", "metrics.steady_state_from=0.1", "disturbance={kind: sinusoid, "
         "amplitude: [3.0, 1.0]}"]

LAWS = {
    "fsmc": [],
    "smc": ["controller.kind=smc", "controller.k=[30.0, 10.0]"],
    "pd": ["controller.kind=pd"],
    "template_smc": ["controller.kind=template_smc"],
    "template_fsmc": ["controller.kind=template_fsmc"],
}
FAULTS = {
    "gain": "{joint: joint1, kind: gain, value: 0.4, start: 0.05}",
    "offset": "{joint: joint2, kind: offset, value: 6.0, start: 0.1, end: 0.2}",
    "mixed": "{joint: joint1, kind: mixed, gain: 0.5, offset: 3.0, start: 0.1}",
    "float": "{joint: joint2, kind: float, start: 0.15}",
    "stuck": "{joint: joint1, kind: stuck, start: 0.1}",
    "saturation": "{joint: joint2, kind: saturation, limit: 5.0}",
    "drift": "{joint: joint1, kind: drift, rate: 40.0, start: 0.1}",
    "noise": "{joint: joint2, kind: noise, std: 5.0}",
    "delay": "{joint: joint1, kind: delay, value: 0.004}",
    "intermittent": "{joint: joint2, kind: intermittent, period: 0.1, duty: 0.5, "
                    "fault: {kind: gain, value: 0.2}}",
    "when": "{joint: joint1, kind: gain, value: 0.3, when: 'abs(e1) < 0.05', latch: true}",
    # A tenfold gain on joint 1 under a low speed limit: the run diverges.
    "diverging": "{joint: joint1, kind: gain, value: 10.0, start: 0.05}",
}


def scenario(law: str, fault: str) -> Scenario:
    extra = ["divergence.max_velocity=3.0"] if fault == "diverging" else []
    return load_scenario(CGF, [*SHORT, *LAWS[law], f"faults=[{FAULTS[fault]}]", *extra])


def episode(sc: Scenario) -> tuple[RunResult, tuple[str, float | None, str]]:
    """The environment's episode under the scenario's controller, as the arrays it shows
    (the observations before each action, the actions, the applied torques) and its end."""
    env = make_env(sc)
    policy = policy_from(make_controller(sc.controller, sc.period, mjcf=sc.nominal_mjcf), sc)
    step, rows = env.reset(), []
    while not step.last():
        obs, action = step.observation, None
        action = policy(step)
        step = env.step(action)
        rows.append((obs, action, env.physics.applied_torque()))
    task = env.task
    column = {key: np.array([obs[key] for obs, _, _ in rows]) for key in rows[0][0]}
    unseen = np.zeros(column["q"].shape)  # what the environment does not show
    arrays = RunResult(
        t=column["t"][:, 0], q=column["q"], qdot=column["qdot"], q_ref=column["q_d"],
        qdot_ref=column["qdot_d"], qddot_ref=column["qddot_d"],
        e=column["q_d"] - column["q"], edot=column["qdot_d"] - column["qdot"],
        tau_cmd=np.array([a for _, a, _ in rows]),
        tau_applied=np.array([f for _, _, f in rows]),
        s=unseen, disturbance=unseen, fault_gain=unseen, fault_offset=unseen)
    return arrays, (task.status, task.status_time, task.status_reason)


SEEN = ("t", "q", "qdot", "q_ref", "qdot_ref", "qddot_ref", "e", "edot", "tau_cmd",
        "tau_applied")


@pytest.mark.parametrize("fault", FAULTS)
@pytest.mark.parametrize("law", LAWS)
def test_simulate_batch_and_environment_agree_bit_for_bit(law: str, fault: str) -> None:
    sc = scenario(law, fault)
    alone = simulate(sc)
    # A second run of another law in the group, so that the first steps in a Batch.
    other = load_scenario(CGF, [*SHORT, "controller.kind=pd", "controller.kp=300.0"])
    batched = simulate_batch([sc, other])[0]
    assert (batched.status, batched.status_time, batched.status_reason) == (
        alone.status, alone.status_time, alone.status_reason)
    assert batched.equal_arrays(alone) and batched.metrics == alone.metrics
    seen, end = episode(sc)
    assert end == (alone.status, alone.status_time, alone.status_reason)
    for name in SEEN:
        np.testing.assert_array_equal(getattr(seen, name), getattr(alone, name), err_msg=name)
    if fault == "diverging":
        assert alone.status == "diverged" and len(alone) < sc.n_samples
        assert alone.status_reason == "joint speed above 3 rad/s"


def test_a_bad_initial_state_is_reset_alike_in_simulate_and_the_environment() -> None:
    sc = load_scenario(CGF, [*SHORT, "controller.kind=pd", "initial.q=[1e300, 0.0]"])
    alone = simulate(sc)
    seen, end = episode(sc)
    assert alone.status == "diverged" and "mjWARN_BADQPOS" in alone.status_reason
    assert end == (alone.status, alone.status_time, alone.status_reason)
    np.testing.assert_array_equal(seen.q, alone.q)  # MuJoCo's reset state at t = 0


class Meddling(PD):
    """A user's law that changes its inputs, and may return a bad sliding variable."""

    bad_s: object = ...  # ... : the law's own

    def compute(self, t, q, qdot, ref):
        command = super().compute(t, q, qdot, ref)
        q += 1.0  # must not reach the record
        return command if self.bad_s is ... else (command.tau, self.bad_s)


def test_a_user_controller_cannot_change_the_record_and_is_checked() -> None:
    from fsmc_mj import UserError

    sc = load_scenario(CGF, [*SHORT, "controller.kind=pd"])
    np.testing.assert_array_equal(simulate(sc, controller=Meddling(sc.period)).q,
                                  simulate(sc).q)
    for bad, said in (([0.0, 0.0, 0.0], "sliding variable [0.0, 0.0, 0.0]: expected 2"),
                      (None, "sliding variable None: expected 2"), (1j, "sliding variable 1j")):
        law = Meddling(sc.period)
        law.bad_s = bad
        with pytest.raises(UserError, match=re.escape(said)):
            simulate(sc, controller=law)
    with pytest.raises(UserError, match="expected a Command"):
        simulate(sc, controller=type("Bare", (PD,), {
            "compute": lambda self, t, q, qdot, ref: PD.compute(self, t, q, qdot, ref).tau})(
                sc.period))
