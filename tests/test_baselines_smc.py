"""The sliding-mode baselines: super-twisting, nonsingular fast terminal and adaptive-gain
SMC (`fsmc_mj.core.controllers`), each checked against its own law, in every engine and
as scenario input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.integrate import quad

from fsmc_mj import UserError, load_scenario, simulate
from fsmc_mj.core.batch import simulate_batch
from fsmc_mj.core.controllers import (
    SMC,
    AdaptiveSMC,
    Controller,
    SuperTwisting,
    TerminalSMC,
    make_controller,
)
from fsmc_mj.core.references import paper_sinusoid
from fsmc_mj.core.scenario import Scenario
from fsmc_mj.sweep import load_sweep
from tests.conftest import SCENARIOS, base_scenario
from tests.test_period import SEEN, episode

CGF = SCENARIOS / "paper" / "cgf_60.yaml"
CHAIN = Path(__file__).parent / "scenarios" / "three_link.yaml"
KINDS = {"super_twisting": SuperTwisting, "terminal_smc": TerminalSMC,
         "adaptive_smc": AdaptiveSMC}
#: The steady error docs/controllers.md states for each law with its default gains on the
#: paper's sinusoid, fault-free (max |e| over t >= 3 s of 10 s, either joint; measured:
#: 3.0e-6, 8.5e-6 and 2.9e-5 rad), well inside the 1e-2 rad the defaults are chosen for.
STEADY = {"super_twisting": 1e-5, "terminal_smc": 2e-5, "adaptive_smc": 1e-4}
#: The computed-torque PD's default gains peak at 1961 N·m on this run: no baseline needs
#: more.
PEAK = 2000.0


def healthy(kind: str, *more: str) -> Scenario:
    """The paper's sinusoid on the paper's arm, 10 s, no fault, under ``kind``."""
    return load_scenario(SCENARIOS / "paper" / "cgf_20.yaml",
                         [f"controller.kind={kind}", "faults=[]", *more])


def steady_error(result) -> float:
    return max(result.metrics[j]["max_steady_error"] for j in ("joint1", "joint2"))


class Recorded:
    """A controller whose state after each period is kept (``states``)."""

    def __init__(self, controller: Controller, name: str) -> None:
        self.controller, self.name, self.states = controller, name, []
        compute = controller.compute

        def recording(t, q, qdot, ref):
            command = compute(t, q, qdot, ref)
            self.states.append(getattr(controller, name).copy())
            return command

        controller.compute = recording  # type: ignore[method-assign]

    def run(self, sc: Scenario):
        self.states.clear()
        result = simulate(sc, controller=self.controller)
        return result, np.array(self.states)


# ------------------------------------------------------------------------ tracking


@pytest.mark.parametrize("kind", KINDS)
def test_each_law_tracks_the_paper_sinusoid_with_its_default_gains(kind: str) -> None:
    result = simulate(healthy(kind))
    assert result.status == "ok"
    assert steady_error(result) <= STEADY[kind]
    assert max(result.metrics[j]["peak_torque"] for j in ("joint1", "joint2")) <= PEAK


@pytest.mark.parametrize("kind", KINDS)
def test_each_law_tracks_an_arm_of_three_joints(kind: str) -> None:
    sc = load_scenario(CHAIN, [f"controller={{kind: {kind}, model: {{kind: mujoco}}}}",
                               "faults=[]"])
    result = simulate(sc)
    assert result.status == "ok" and result.tau_cmd.shape == (sc.n_samples, 3)
    assert max(result.metrics[j]["max_steady_error"]
               for j in ("joint1", "joint2", "joint3")) < 1e-4


# ------------------------------------------------------------------- super-twisting


def test_super_twisting_command_is_continuous_where_smc_jumps() -> None:
    # On the surface (t >= 5 s) the command moves by at most 40 N·m from one period to
    # the next (0.7 rad/s² on joint 1); the SMC with the same λ and k = k1 jumps by
    # 2 k M(q) each time sign(s) flips.
    sta = Recorded(make_controller(healthy("super_twisting").controller, 1e-3), "v")
    result, v = sta.run(healthy("super_twisting"))
    smc = simulate(healthy("smc", "controller.lambda=20", "controller.k=30"))
    late = result.t >= 5.0
    assert np.abs(result.s[late]).max() < 1e-3
    jump = np.abs(np.diff(result.tau_cmd[late], axis=0)).max()
    smc_jump = np.abs(np.diff(smc.tau_cmd[late], axis=0)).max()
    assert jump <= 40.0 and smc_jump > 25 * jump
    # v is the forward-Euler integral of k2 sign(s) over the period, from 0.
    k2 = sta.controller.k2
    np.testing.assert_allclose(v, 1e-3 * k2 * np.cumsum(np.sign(result.s), axis=0),
                               rtol=0, atol=1e-9)


# ------------------------------------------------------------------------- adaptive


def test_adaptive_gain_grows_under_a_fault_up_to_its_bound() -> None:
    faulted = load_scenario(CGF, ["controller.kind=adaptive_smc", "duration=3.0",
                                  "metrics.steady_state_from=1.5"])
    law = Recorded(make_controller(faulted.controller, faulted.period), "gain")
    result, gain = law.run(faulted)
    assert result.status == "ok"
    k0, k_max = law.controller.k0, law.controller.k_max
    assert np.all(gain >= k0) and np.all(gain <= k_max)
    assert np.all(gain[-1] > 10 * k0)  # the 60 % torque loss needs more than k0 = 5
    assert steady_error(result) < 0.01
    # The same fault with a low ceiling: the gain stops at it, exactly.
    capped = load_scenario(CGF, ["controller.kind=adaptive_smc", "controller.k_max=30",
                                 "duration=3.0", "metrics.steady_state_from=1.5"])
    law = Recorded(make_controller(capped.controller, capped.period), "gain")
    _, gain = law.run(capped)
    assert gain.max() == 30.0 and np.any(gain[-1] == 30.0)


def test_adaptive_gain_stops_growing_when_healthy_and_reset_restores_it() -> None:
    sc = healthy("adaptive_smc")
    law = Recorded(make_controller(sc.controller, sc.period), "gain")
    result, gain = law.run(sc)
    # Joint 2 starts off the surface (s = π): its gain grows while it reaches it, then
    # only decreases (|s| < ε); joint 1 starts on it and keeps k0.
    after = result.t >= 1.0
    assert np.all(gain[:, 0] == 5.0)
    assert 10.0 < gain[after, 1].max() < 100.0
    assert np.all(np.diff(gain[after], axis=0) <= 0.0)
    # The gain is state: `simulate` resets it, and the same run repeats bit for bit.
    again, repeated = law.run(sc)
    assert again.equal_arrays(result) and np.array_equal(repeated, gain)
    law.controller.reset()
    assert np.array_equal(law.controller.gain, law.controller.k0)


# ------------------------------------------------------------------------- terminal

G1, G2, K1, K2 = 1.5, 1.2, 1.0, 0.05


def set_point(controller: dict, e0: float, rate: float):
    """A constant reference e0 away from rest on both joints, ė(0) = -rate."""
    return simulate(load_scenario(base_scenario(
        controller=controller, duration=1.0,
        reference={"kind": "constant", "value": [1.0 + e0, e0]},
        initial={"q": [1.0, 0.0], "qdot": [rate, rate]})))


def test_terminal_smc_reaching_follows_its_law() -> None:
    # From rest, e = 0.05: ṡ = -k2 γ2 |ė|^(γ2-1) (κ s + η sign s), from the equivalent
    # control and the reaching law (a wrong |ė|^(2-γ2) factor breaks it).
    result = set_point({"kind": "terminal_smc"}, 0.05, 0.0)
    s, edot = result.s, result.edot
    law = -K2 * G2 * np.abs(edot) ** (G2 - 1) * (300.0 * s + 0.1 * np.sign(s))
    sdot = np.diff(s, axis=0) / 1e-3
    mid = 0.5 * (law[1:] + law[:-1])
    scale = np.abs(mid).max()
    assert scale > 0.5
    # From the 5th period: at ė = 0 the factor |ė|^0.2 has no slope to follow.
    assert np.abs(sdot[5:] - mid[5:]).max() < 0.03 * scale


def test_terminal_smc_error_reaches_zero_in_the_finite_time_of_its_surface() -> None:
    # Started on s = 0, e follows ė = -((e + k1 e^γ1)/k2)^(1/γ2): it reaches a level
    # in the time the integral gives, and 0 in finite time; the linear SMC with the same
    # slope at the start (λ = |ė(0)|/e0, also on its surface) only decays like e^(-λt).
    e0 = 0.05
    rate = ((e0 + K1 * e0 ** G1) / K2) ** (1 / G2)
    terminal = set_point({"kind": "terminal_smc"}, e0, rate)
    assert abs(terminal.s[0]).max() < 1e-12
    for level in (1e-3, 1e-4, 1e-5):
        expected = quad(lambda x: (K2 / (x + K1 * x ** G1)) ** (1 / G2), level, e0)[0]
        reached = terminal.t[np.argmax(np.abs(terminal.e).max(axis=1) <= level)]
        assert abs(reached - expected) < 0.01 * expected + 2e-3, level
    total = quad(lambda x: (K2 / (x + K1 * x ** G1)) ** (1 / G2), 0.0, e0)[0]  # 0.29 s
    linear = set_point({"kind": "smc", "lambda": rate / e0, "k": 1.0}, e0, rate)
    # When the terminal law's error is 1e-5, the linear one's is still e0 e^(-λ t) = 3e-4.
    assert np.abs(linear.e[np.argmax(np.abs(terminal.e).max(axis=1) <= 1e-5)]).min() > 1e-4
    # From the finite time on, what is left is the sampled law's floor, |e| < 1e-6.
    after = terminal.t >= total
    assert np.abs(terminal.e[after]).max() < 1e-6
    assert np.abs(linear.e[after][0]).min() > 20 * np.abs(terminal.e[after]).max()


# ----------------------------------------------------------------------- engines

#: Per-run gains, healthy and faulted, of each law: one lockstep group.
MIXED = {
    "super_twisting": [],
    "super_twisting gains": ["controller.lambda=[10.0, 30.0]", "controller.k1=[20.0, 40.0]",
                             "controller.k2=[200.0, 500.0]"],
    "terminal_smc": [],
    "terminal_smc gains": ["controller.k1=[0.5, 2.0]", "controller.k2=[0.05, 0.1]",
                           "controller.kappa=[100.0, 500.0]", "controller.eta=[0.0, 1.0]"],
    "terminal_smc exponents": ["controller.gamma1=2.0", "controller.gamma2=1.5"],
    "adaptive_smc": [],
    "adaptive_smc gains": ["controller.k0=[1.0, 10.0]", "controller.k_max=[50.0, 80.0]",
                           "controller.gamma=[0.0, 500.0]", "controller.epsilon=[0.0, 0.01]",
                           "controller.phi=[0.01, 0.2]"],
}


def mixed(name: str, *more: str) -> Scenario:
    kind = name.split()[0]
    return load_scenario(CGF, ["duration=0.6", "metrics.steady_state_from=0.3",
                               f"controller.kind={kind}", *MIXED[name], *more])


def test_the_batched_engine_and_the_environment_give_each_law_s_runs_bit_for_bit() -> None:
    scenarios = [mixed(name, *faults) for name in MIXED
                 for faults in ([], ["faults=[{joint: joint2, kind: offset, value: 6.0, "
                                     "start: 0.1}]"], ["faults=[]"])]
    for batched, sc in zip(simulate_batch(scenarios), scenarios, strict=True):
        alone = simulate(sc)
        assert batched.equal_arrays(alone) and batched.metrics == alone.metrics
    for name in ("super_twisting gains", "terminal_smc", "adaptive_smc gains"):
        sc = mixed(name)
        alone = simulate(sc)
        seen, end = episode(sc)
        assert end == (alone.status, alone.status_time, alone.status_reason)
        for array in SEEN:
            np.testing.assert_array_equal(getattr(seen, array), getattr(alone, array),
                                          err_msg=f"{name}: {array}")


@pytest.mark.parametrize("cls, gains", [
    (SuperTwisting, {"lam": [[20.0, 5.0], [1.0, 40.0]], "k1": [[30.0, 1.0], [10.0, 60.0]],
                     "k2": [[300.0, 10.0], [50.0, 900.0]]}),
    (TerminalSMC, {"k1": [[1.0, 0.0], [3.0, 0.5]], "k2": [[0.05, 0.5], [0.01, 1.0]],
                   "kappa": [[300.0, 0.0], [10.0, 50.0]], "eta": [[0.1, 2.0], [0.0, 1.0]]}),
    (AdaptiveSMC, {"lam": [[20.0, 5.0], [1.0, 40.0]], "k0": [[5.0, 0.0], [1.0, 9.0]],
                   "k_max": [[50.0, 20.0], [1.0, 90.0]], "gamma": [[200.0, 1e4], [0.0, 3.0]],
                   "epsilon": [[0.005, 0.0], [1.0, 0.1]], "phi": [[0.05, 1.0], [0.01, 2.0]]}),
])
def test_a_stacked_controller_computes_each_row_as_alone(cls, gains) -> None:
    rows = [cls(1e-3, **{k: v[b] for k, v in gains.items()}) for b in range(2)]
    stacked = Controller.stack(rows)
    assert stacked.shape == (2, 2)
    reference = paper_sinusoid()
    rng = np.random.default_rng(1)
    for n in range(200):  # the state (v, the gain) evolves: each row keeps its own
        q, qdot = rng.normal(size=(2, 2)), rng.normal(size=(2, 2))
        q[0, n % 2] = reference(n * 1e-3).q[n % 2]  # e = 0 exactly, now and then
        ref = reference(n * 1e-3)
        tau, s = stacked.compute(n * 1e-3, q, qdot, ref)
        for b, single in enumerate(rows):
            alone = single.compute(n * 1e-3, q[b], qdot[b], ref)
            assert np.array_equal(tau[b], alone.tau) and np.array_equal(s[b], alone.s)


def test_only_equal_exponents_stack() -> None:
    with pytest.raises(ValueError, match="stacked"):
        Controller.stack([TerminalSMC(1e-3), TerminalSMC(1e-3, gamma1=2.0)])
    with pytest.raises(ValueError, match="stacked"):
        Controller.stack([SuperTwisting(1e-3), SMC(1e-3)])
    assert Controller.stack([AdaptiveSMC(1e-3), AdaptiveSMC(1e-3, k0=(1.0, 2.0))]).shape == (
        2, 2)


def test_the_law_is_bounded_where_the_error_or_its_rate_is_zero() -> None:
    # No negative power: e = ė = 0 (on the reference) and ė = 0 alone give finite torques.
    law, ref = TerminalSMC(1e-3), paper_sinusoid()(0.0)
    at_rest = law.compute(0.0, ref.q.copy(), ref.qdot.copy(), ref)
    assert np.array_equal(at_rest.s, np.zeros(2))
    np.testing.assert_array_equal(at_rest.tau, law.torque_for(ref.q, ref.qdot, ref.qddot))
    off = law.compute(0.0, ref.q - 0.1, ref.qdot.copy(), ref)
    assert np.all(np.isfinite(off.tau)) and np.all(off.s > 0)


# ----------------------------------------------------------------------- scenarios


def test_a_scenario_of_each_kind_loads_with_its_defaults(tmp_path: Path) -> None:
    defaults = {
        "super_twisting": {"lambda": [20.0, 20.0], "k1": [30.0, 30.0], "k2": [300.0, 300.0]},
        "terminal_smc": {"gamma1": 1.5, "gamma2": 1.2, "k1": [1.0, 1.0], "k2": [0.05, 0.05],
                         "kappa": [300.0, 300.0], "eta": [0.1, 0.1]},
        "adaptive_smc": {"lambda": [20.0, 20.0], "k0": [5.0, 5.0], "k_max": [500.0, 500.0],
                         "gamma": [200.0, 200.0], "epsilon": [0.005, 0.005],
                         "phi": [0.05, 0.05]},
    }
    for kind, cls in KINDS.items():
        path = tmp_path / f"{kind}.yaml"
        path.write_text(yaml.safe_dump(base_scenario(controller={"kind": kind})))
        sc = load_scenario(path)
        resolved = yaml.safe_load(sc.resolved_yaml())["controller"]
        assert resolved == {"kind": kind, **defaults[kind], "model": resolved["model"]}
        controller = make_controller(sc.controller, sc.period)
        assert type(controller) is cls and controller.batchable
        # The class's own defaults are the scenario's.
        plain = cls(sc.period)
        for name in cls.gains:
            np.testing.assert_array_equal(getattr(controller, name), getattr(plain, name))


def test_a_sweep_addresses_the_keys_of_each_kind(tmp_path: Path) -> None:
    spec = tmp_path / "sweep.yaml"
    spec.write_text(yaml.safe_dump({
        "base": str(CGF), "overrides": {"duration": 0.5, "metrics.steady_state_from": 0.2,
                                        "controller.kind": "terminal_smc"},
        "axes": [{"key": "controller.gamma2", "values": [1.1, 1.4]},
                 {"key": "controller.kappa", "values": [100.0, [300.0, 50.0]]}]}))
    points = load_sweep(spec).points
    assert [(p.scenario.controller.gamma2, p.scenario.controller.kappa) for p in points] == [
        (1.1, (100.0, 100.0)), (1.1, (300.0, 50.0)), (1.4, (100.0, 100.0)),
        (1.4, (300.0, 50.0))]
    spec.write_text(yaml.safe_dump({
        "base": str(CGF), "axes": [{"key": "controller.kind",
                                    "values": ["super_twisting", "adaptive_smc"]}]}))
    assert [p.scenario.controller.kind for p in load_sweep(spec).points] == [
        "super_twisting", "adaptive_smc"]
    spec.write_text(yaml.safe_dump({
        "base": str(CGF), "overrides": {"controller.kind": "adaptive_smc"},
        "axes": [{"key": "controller.k_max", "values": [100.0, 1.0]}]}))
    with pytest.raises(UserError, match=r"axes\.0\.values\.1: controller\.k_max=1\.0: "
                                        r"controller\.k_max: must be >= k0"):
        load_sweep(spec)


GOOD = """\
name: bad
duration: 1.0
timestep: 0.001
initial: {q: [1.0, 0.0]}
controller:
  kind: KIND
  KEY: VALUE
"""
BAD = [
    ("super_twisting", "k1", "-1.0", "controller.k1: must be > 0 for each joint, got [-1.0, "
                                     "-1.0]"),
    ("super_twisting", "lambda", "[20.0, 0.0]",
     "controller.lambda: must be > 0 for each joint, got [20.0, 0.0]"),
    ("super_twisting", "k2", "[1, 2, 3]",
     "controller.k2: 3 values given, the plant has 2 joints (joint1, joint2)"),
    ("terminal_smc", "gamma2", "2.5", "controller.gamma2: must be in (1, 2), got 2.5"),
    ("terminal_smc", "gamma2", "1.0", "controller.gamma2: must be in (1, 2), got 1.0"),
    ("terminal_smc", "gamma1", "1.1",
     "controller.gamma1: must be greater than gamma2 (1.2), got 1.1"),
    ("terminal_smc", "k2", "0.0", "controller.k2: must be > 0 for each joint"),
    ("terminal_smc", "eta", "-0.1", "controller.eta: must be >= 0 for each joint"),
    ("adaptive_smc", "k_max", "[1.0, 600.0]",
     "controller.k_max: must be >= k0 ([5.0, 5.0]) for each joint, got [1.0, 600.0]"),
    ("adaptive_smc", "phi", "0.0", "controller.phi: must be > 0 for each joint"),
    ("adaptive_smc", "gamma", "-5.0", "controller.gamma: must be >= 0 for each joint"),
    ("adaptive_smc", "epsilon", "-0.01", "controller.epsilon: must be >= 0 for each joint"),
    ("adaptive_smc", "alpha", "0.5",
     "controller.alpha: unknown key: 'alpha' is a key of kind 'fsmc' or 'template_fsmc', "
     "and controller.kind is 'adaptive_smc'"),
]


@pytest.mark.parametrize(("kind", "key", "value", "expected"), BAD,
                         ids=[f"{b[0]}.{b[1]}={b[2]}" for b in BAD])
def test_bad_gains_are_refused_in_one_located_line(tmp_path: Path, kind, key, value,
                                                   expected) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(GOOD.replace("KIND", kind).replace("KEY", key).replace("VALUE", value))
    with pytest.raises(UserError) as info:
        load_scenario(path)
    message = str(info.value)
    assert "\n" not in message
    assert f"{path}:7: {expected}" in message, message
    with pytest.raises(UserError) as info:  # the same value from the command line
        load_scenario(CGF, [f"controller.kind={kind}", f"controller.{key}={value}"])
    reason = expected.removeprefix(f"controller.{key}: ")
    assert str(info.value).startswith(f"--set controller.{key}={value}: {reason}")


def test_the_controllers_refuse_bad_exponents() -> None:
    with pytest.raises(ValueError, match=r"gamma2 must be in \(1, 2\), got 2.0"):
        TerminalSMC(1e-3, gamma1=3.0, gamma2=2.0)
    with pytest.raises(ValueError, match=r"gamma1 must be greater than gamma2 \(1.5\)"):
        TerminalSMC(1e-3, gamma1=1.5, gamma2=1.5)
