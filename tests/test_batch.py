"""The batched engine gives every run the result it has alone (`fsmc_mj.core.batch`)."""

from __future__ import annotations

import numpy as np
import pytest

from fsmc_mj import load_scenario, simulate
from fsmc_mj.core.batch import physics_key, simulate_batch
from fsmc_mj.core.controllers import FSMC, PD, SMC, Controller
from fsmc_mj.core.references import paper_sinusoid
from fsmc_mj.core.result import RunResult
from tests.conftest import SCENARIOS

CGF = SCENARIOS / "paper" / "cgf_60.yaml"
SHORT = ["duration=0.6", "metrics.steady_state_from=0.3"]

#: Runs of one physics group: every law, per-run gains, fault kinds, initial states.
MIXED = {
    "fsmc": [],
    "fsmc gains": ["controller.C=[10.0, 30.0]", "controller.K=[2.0, 8.0]",
                   "controller.epsilon=[0.5, 3.0]", "controller.phi=[0.2, 2.0]"],
    "fsmc alpha": ["controller.alpha=0.3"],
    "fsmc difference": ["controller.fractional.derivative=difference"],
    "fsmc l1 (alone)": ["controller.fractional.method=l1"],
    "smc": ["controller.kind=smc", "controller.k=[30.0, 10.0]"],
    "smc model": ["controller.kind=smc", "controller.model.v=12.0"],
    "pd": ["controller.kind=pd", "initial.q=[0.8, 0.2]", "initial.qdot=[0.5, -0.5]"],
    "no faults": ["controller.kind=pd", "faults=[]"],
    "windowed": ["faults=[{joint: joint1, kind: mixed, gain: 0.5, offset: 3.0, start: 0.1, "
                 "end: 0.35}, {joint: joint2, kind: float, start: 0.2}]"],
    "stuck, saturation": ["faults=[{joint: joint1, kind: stuck, start: 0.15}, "
                          "{joint: joint2, kind: saturation, limit: 20.0}]"],
    "drift, noise": ["seed=3", "faults=[{joint: joint1, kind: drift, rate: 40.0, start: 0.1}, "
                     "{joint: joint2, kind: noise, std: 5.0}]"],
    "delay, intermittent": ["faults=[{joint: joint1, kind: delay, value: 0.004}, "
                            "{joint: joint2, kind: intermittent, period: 0.1, duty: 0.5, "
                            "fault: {kind: gain, value: 0.2}}]"],
    "offset on command": ["faults=[{joint: joint2, kind: offset, value: 4.0, "
                          "offset_on: command, start: 0.2}]"],
    "rho on model (alone)": ["faults=[{joint: joint1, kind: gain, value: 0.5, "
                             "rho_on: model}]"],
    "conditional": ["controller.kind=smc", "faults=[{joint: joint1, kind: gain, value: 0.3, "
                    "when: 'abs(e1) < 0.05', latch: true}]"],
}


def assert_same(batched: RunResult, alone: RunResult) -> None:
    """Every array within 1e-9 (the contract), same status and time."""
    assert (batched.status, batched.status_time, batched.status_reason) == (
        alone.status, alone.status_time, alone.status_reason)
    mine, theirs = batched.arrays(), alone.arrays()
    assert mine.keys() == theirs.keys()
    for name, array in theirs.items():
        assert mine[name].shape == array.shape, name
        assert mine[name].dtype == array.dtype, name
        if array.dtype == bool:
            assert np.array_equal(mine[name], array), name
        else:
            assert np.max(np.abs(mine[name] - array), initial=0.0) <= 1e-9, name


def test_a_mixed_batch_equals_each_run_alone() -> None:
    scenarios = [load_scenario(CGF, [*SHORT, *o]) for o in MIXED.values()]
    assert len({physics_key(s) for s in scenarios}) == 1  # one lockstep group
    for batched, scenario in zip(simulate_batch(scenarios), scenarios, strict=True):
        alone = simulate(scenario)
        assert_same(batched, alone)
        # In practice bit-identical, which keeps sweep tables byte-identical.
        assert batched.equal_arrays(alone) and batched.metrics == alone.metrics


def test_groups_by_physics_and_keeps_the_order() -> None:
    overrides = [["timestep=0.002"], [], ["disturbance={kind: sinusoid, amplitude: [2.0, 1.0], "
                                         "frequency: [1.0, 3.0]}"], ["timestep=0.002"], [],
                 ["plant.payload_mass=1.5"]]
    scenarios = [load_scenario(CGF, [*SHORT, *o]) for o in overrides]
    assert len({physics_key(s) for s in scenarios}) == 4
    for batched, scenario in zip(simulate_batch(scenarios), scenarios, strict=True):
        assert batched.scenario_name == scenario.name
        assert_same(batched, simulate(scenario))


def test_a_diverging_run_stops_alone_and_the_others_go_on() -> None:
    diverging = ["controller.kind=pd", "duration=2.0",
                 "faults=[{joint: joint1, kind: gain, value: 100.0, start: 0.4}]"]
    bad_acceleration = ["controller.kind=pd", "faults=[{joint: joint2, kind: offset, "
                        "value: 1.0e+15, start: 0.25}]"]
    overrides = [["duration=2.0"], diverging, ["duration=2.0", "controller.kind=smc"],
                 ["duration=2.0", *bad_acceleration]]
    scenarios = [load_scenario(CGF, [*o, "metrics.steady_state_from=0.2"]) for o in overrides]
    results = simulate_batch(scenarios)
    alone = [simulate(s) for s in scenarios]
    assert [r.status for r in alone] == ["ok", "diverged", "ok", "diverged"]
    assert "rad/s" in alone[1].status_reason and "mjWARN_BADQACC" in alone[3].status_reason
    for batched, single in zip(results, alone, strict=True):
        assert_same(batched, single)
    assert len(results[1]) < len(results[0]) == scenarios[0].n_samples


@pytest.mark.parametrize("cls, gains", [
    (SMC, {"lam": [[1.0, 2.0], [3.0, 0.5]], "k": [[1.0, 1.0], [20.0, 5.0]]}),
    (PD, {"kp": [[400.0, 100.0], [50.0, 900.0]], "kd": [[40.0, 10.0], [5.0, 60.0]]}),
    (FSMC, {"C": [[20.0, 5.0], [1.0, 2.0]], "K": [[5.0, 5.0], [1.0, 9.0]],
            "epsilon": [[1.0, 0.1], [2.0, 2.0]], "phi": [[1.0, 1.0], [0.1, 3.0]]}),
])
def test_a_stacked_controller_computes_each_row_as_alone(cls, gains) -> None:
    rows = [cls(1e-3, **{k: v[b] for k, v in gains.items()}) for b in range(2)]
    stacked = Controller.stack(rows)
    assert stacked.shape == (2, 2)
    reference = paper_sinusoid()
    rng = np.random.default_rng(0)
    for n in range(50):
        q, qdot = rng.normal(size=(2, 2)), rng.normal(size=(2, 2))
        ref = reference(n * 1e-3)
        tau, s = stacked.compute(n * 1e-3, q, qdot, ref)
        for b, single in enumerate(rows):
            alone = single.compute(n * 1e-3, q[b], qdot[b], ref)
            assert np.array_equal(tau[b], alone.tau) and np.array_equal(s[b], alone.s)


def test_only_equal_structures_stack() -> None:
    with pytest.raises(ValueError, match="stacked"):
        Controller.stack([SMC(1e-3), PD(1e-3)])
    with pytest.raises(ValueError, match="stacked"):
        Controller.stack([FSMC(1e-3, alpha=0.5), FSMC(1e-3, alpha=0.6)])
    with pytest.raises(ValueError, match="stacked"):
        Controller.stack([FSMC(1e-3, method="l1"), FSMC(1e-3, method="l1")])
    assert Controller.stack([FSMC(1e-3), FSMC(1e-3, C=(1.0, 2.0))]).shape == (2, 2)
    with pytest.raises(ValueError, match="shape"):
        SMC(1e-3, lam=np.ones((2, 3)))


def test_runs_in_lockstep_write_the_logs_they_write_alone(tmp_path) -> None:
    from mcap.reader import make_reader

    from fsmc_mj import load_log
    from fsmc_mj.recorders.mcap_log import McapRecorder

    def messages(path):
        with open(path, "rb") as f:
            return [(c.topic, m.log_time, m.data)
                    for _, c, m in make_reader(f).iter_messages(log_time_order=False)]

    scenarios = [load_scenario(CGF, [*SHORT, *MIXED[name]]) for name in
                 ("fsmc", "smc", "pd", "fsmc l1 (alone)")]
    together = [[McapRecorder(tmp_path / "batch")] for _ in scenarios]
    results = simulate_batch(scenarios, recorders=together)
    for scenario, result, (recorder,) in zip(scenarios, results, together, strict=True):
        alone = McapRecorder(tmp_path / "alone")
        assert simulate(scenario, recorders=[alone]).equal_arrays(result)
        assert load_log(recorder.path).equal_arrays(result)
        assert messages(recorder.path) == messages(alone.path)


def test_no_run_starts_once_a_signal_interrupted_one(monkeypatch) -> None:
    # Two groups (durations differ): a Ctrl-C in the first leaves the second unstarted.
    compute = PD.compute

    def interrupted_at_02(self, t, q, qdot, ref):
        if t >= 0.2:
            raise KeyboardInterrupt
        return compute(self, t, q, qdot, ref)

    monkeypatch.setattr(PD, "compute", interrupted_at_02)
    first, second = simulate_batch([load_scenario(CGF, [*SHORT, "controller.kind=pd"]),
                                    load_scenario(CGF, ["duration=0.7", "controller.kind=pd",
                                                        "metrics.steady_state_from=0.3"])])
    assert (first.status, len(first), first.status_time) == ("interrupted", 200, 0.2)
    assert (second.status, len(second), second.status_time) == ("interrupted", 0, 0.0)
    assert second.status_reason == first.status_reason == "interrupted by the user"
    assert second.metrics["run"]["samples"] == 0


def test_every_plant_is_built_before_any_run_starts(tmp_path) -> None:
    from fsmc_mj import UserError
    from fsmc_mj.recorders.mcap_log import McapRecorder

    good = load_scenario(CGF, SHORT)
    bad = load_scenario(CGF, ["duration=0.7", "metrics.steady_state_from=0.3",
                              "plant.length_scale=1e300"])
    with pytest.raises(UserError, match="plant variant cannot be built"):
        simulate_batch([good, bad], recorders=[[McapRecorder(tmp_path)], []])
    assert list(tmp_path.iterdir()) == []
