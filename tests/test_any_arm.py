"""An arm other than the paper's, end to end: the three-link chain of
tests/models/three_link.xml (a motor per joint, `plant: {model: PATH}`) under PD, SMC and
FSMC with their own MuJoCo nominal model, through `simulate`, the batched engine, the
environment, a sweep, the MCAP and Rerun logs and `load_log`."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import yaml

from fsmc_mj import load_log, load_scenario, simulate
from fsmc_mj.core.batch import simulate_batch
from fsmc_mj.core.scenario import Scenario
from fsmc_mj.recorders.mcap_log import McapRecorder
from fsmc_mj.recorders.rerun_rec import RerunRecorder
from fsmc_mj.sweep import run_sweep
from tests.test_period import SEEN, episode

CHAIN = Path(__file__).parent / "scenarios" / "three_link.yaml"
JOINTS = ("joint1", "joint2", "joint3")
LAWS = {
    "pd": [],
    "smc": ["controller={kind: smc, lambda: 20.0, k: 30.0, model: {kind: mujoco}}"],
    "fsmc": ["controller={kind: fsmc, model: {kind: mujoco}}"],
}


def chain(law: str, *more: str) -> Scenario:
    return load_scenario(CHAIN, [*LAWS[law], *more])


@pytest.mark.parametrize("law", LAWS)
def test_every_law_tracks_the_chain_and_its_log_reads_back_exactly(law: str,
                                                                   tmp_path: Path) -> None:
    sc = chain(law)
    assert sc.joint_names == JOINTS
    mcap = McapRecorder(tmp_path)
    rrd = RerunRecorder(rrd_path=lambda: tmp_path / f"{law}.rrd")
    result = simulate(sc, recorders=[mcap, rrd])
    assert result.status == "ok" and result.q.shape == (sc.n_samples, 3)
    assert list(result.metrics) == [*JOINTS, "run"]
    # Joint 3 keeps half its torque from 1 s (the fault) and lags; healthy, every joint
    # tracks to 1e-2 rad.
    np.testing.assert_array_equal(result.fault_gain[result.t >= 1.0, 2], 0.5)
    assert result.metrics["joint3"]["max_steady_error"] > 0.1
    healthy = simulate(chain(law, "faults=[]"))
    assert max(healthy.metrics[j]["max_steady_error"] for j in JOINTS) < 1e-2
    np.testing.assert_array_equal(result.fault_gain[:, :2], 1.0)
    assert load_log(mcap.path).equal_arrays(result)
    assert (tmp_path / f"{law}.rrd").stat().st_size > 0


def test_the_batched_engine_and_the_environment_give_the_chain_s_runs_bit_for_bit() -> None:
    scenarios = [chain(law) for law in LAWS]
    for batched, sc in zip(simulate_batch(scenarios), scenarios, strict=True):
        alone = simulate(sc)
        assert batched.equal_arrays(alone) and batched.metrics == alone.metrics
        seen, end = episode(sc)
        assert end == (alone.status, alone.status_time, alone.status_reason)
        for name in SEEN:
            np.testing.assert_array_equal(getattr(seen, name), getattr(alone, name),
                                          err_msg=name)


def test_a_sweep_over_the_chain_has_a_column_per_joint(tmp_path: Path) -> None:
    spec = tmp_path / "chain.yaml"
    spec.write_text(yaml.safe_dump({
        "base": str(CHAIN), "overrides": {"duration": 1.0, "faults": []},
        "axes": [{"key": "controller.kp", "values": [200.0, 400.0]},
                 {"key": "controller.kd", "values": [[30.0, 30.0, 20.0], 40.0]}]}))
    table = run_sweep(spec, out_dir=tmp_path / "out", workers=1)
    rows = list(csv.DictReader(table.open()))
    assert len(rows) == 4 and {r["status"] for r in rows} == {"ok"}
    for joint in JOINTS:
        assert f"{joint}.max_abs_error" in rows[0]
    kept = simulate(chain("pd", "duration=1.0", "faults=[]", "controller.kp=400.0",
                          "controller.kd=40.0"))
    last = next(r for r in rows if r["controller.kp"] == "400.0" and r["controller.kd"] == "40.0")
    assert float(last["joint3.rmse"]) == kept.metrics["joint3"]["rmse"]
