"""Streaming runs: a run that keeps no samples writes the same log and metrics, and the
memory of `fsmc-mj run` does not grow with the simulated duration."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml

from fsmc_mj import load_log, load_scenario, simulate
from fsmc_mj.recorders.mcap_log import McapRecorder
from tests.conftest import SCENARIOS

CGF = SCENARIOS / "paper" / "cgf_60.yaml"


def test_a_run_that_keeps_no_samples_logs_and_measures_the_same(tmp_path: Path) -> None:
    # 3.5 s: three full blocks of samples and a partial one, faults and a diverse signal.
    sc = load_scenario(CGF, ["duration=3.5", "metrics.steady_state_from=1.0",
                             "faults.0.start=1.2",
                             "disturbance={kind: noise, std: [2.0, 1.0]}"])
    kept, streamed = McapRecorder(tmp_path / "kept"), McapRecorder(tmp_path / "streamed")
    whole = simulate(sc, recorders=[kept])
    light = simulate(sc, recorders=[streamed], keep=False)
    assert len(light) == 0 and len(whole) == sc.n_samples
    assert (light.status, light.metrics) == (whole.status, whole.metrics)
    assert load_log(streamed.path).equal_arrays(whole)
    assert load_log(kept.path).equal_arrays(whole)


def test_a_diverging_streamed_run_ends_where_the_kept_one_does(tmp_path: Path) -> None:
    sc = load_scenario(CGF, ["duration=3.0", "metrics.steady_state_from=1.0",
                             "faults.0.value=10.0", "faults.0.start=1.5",
                             "divergence.max_velocity=12.0"])
    recorder = McapRecorder(tmp_path)
    whole, light = simulate(sc), simulate(sc, recorders=[recorder], keep=False)
    assert whole.status == "diverged" and 1000 < len(whole) < sc.n_samples
    assert (light.status, light.status_time, light.status_reason, light.metrics) == (
        whole.status, whole.status_time, whole.status_reason, whole.metrics)
    assert load_log(recorder.path).equal_arrays(whole)


PEAK_RSS = """
import resource, subprocess, sys
subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL)
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
"""


def peak_rss_kib(tmp_path: Path, duration: float) -> int:
    """Peak resident memory of `fsmc-mj run` of a PD run of ``duration`` s, KiB."""
    doc = {"name": f"pd{int(duration)}", "duration": duration, "controller": {"kind": "pd"},
           "faults": [{"joint": "joint1", "kind": "gain", "value": 0.5, "start": 1.0}]}
    path = tmp_path / f"{doc['name']}.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = subprocess.run(
        [sys.executable, "-c", PEAK_RSS, sys.executable, "-c",
         "from fsmc_mj.cli import main; main()", "run", str(path),
         "--out", str(tmp_path / "logs"), "--json"],
        capture_output=True, text=True, check=True)
    return int(out.stdout.split()[-1])


def test_the_memory_of_a_cli_run_does_not_grow_with_its_duration(tmp_path: Path) -> None:
    short, long = peak_rss_kib(tmp_path, 20.0), peak_rss_kib(tmp_path, 200.0)
    # Streamed, 180 000 more periods add the steady-window torque (16 bytes a period) and
    # the log's index: about 5 MiB. Kept samples add about 40 MiB.
    assert long - short < 12 * 1024, (short, long)
    logs = sorted((tmp_path / "logs").glob("pd200*.mcap"))
    assert len(logs) == 1 and len(load_log(logs[0])) == 200_000
