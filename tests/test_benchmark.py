"""The benchmark: suite loading, common random numbers, metrics, statistics, report, CLI."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy import stats as sst

from fsmc_mj import sweep as sweep_mod
from fsmc_mj.benchmark import load_suite, run_benchmark
from fsmc_mj.benchmark import stats as bstats
from fsmc_mj.benchmark.measures import integrals, recovery
from fsmc_mj.benchmark.study import read_results
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.metrics import format_value
from tests.conftest import ROOT, SCENARIOS, cli

CGF = str(SCENARIOS / "paper" / "cgf_60.yaml")
SHORT = {"duration": 1.0, "metrics.steady_state_from": 0.5,
         "plant.torque_limit": [2000.0, 2000.0]}


def tiny_suite(directory: Path, **changes) -> Path:
    """Two controllers, a random fault scenario and a deterministic healthy one, 1 s runs."""
    data = {
        "controllers": {"smc": {"kind": "smc", "lambda": 5.0, "k": 10.0},
                        "fsmc": {"kind": "fsmc"}},
        "scenarios": {
            "gain": {"file": CGF, "overrides": SHORT, "tier": "hard",
                     "random": [{"key": "faults.0.start", "distribution": "uniform",
                                 "low": 0.2, "high": 0.4},
                                {"key": "faults.0.value", "distribution": "uniform",
                                 "low": 0.3, "high": 0.7}]},
            "healthy": {"file": CGF, "overrides": {**SHORT, "faults": []}, "tier": "easy"},
        },
        "seeds": [0, 1, 2],
        "reference": "smc",
        "failure_bound": 2.0,
        "recovery": {"band": 0.2, "dwell": 0.1, "window": 0.3},
        "bootstrap_resamples": 500,
    }
    data.update(changes)
    path = directory / "suite.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def done(tmp_path_factory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("bench")
    suite = tiny_suite(base)
    out = base / "out"
    run_benchmark(load_suite(suite), out, workers=2)
    return suite, out


def test_common_random_numbers(tmp_path):
    suite = load_suite(tiny_suite(tmp_path))
    by_draw: dict[tuple[str, int], list] = {}
    for p in suite.points:
        resolved = p.scenario.resolved()
        resolved.pop("controller")
        resolved.pop("name")
        by_draw.setdefault((p.values["scenario"], p.values["seed"]), []).append(resolved)
    for key, scenarios in by_draw.items():
        assert len(scenarios) == 2 and scenarios[0] == scenarios[1], key  # same draws
        assert scenarios[0]["seed"] == key[1]  # the noise seed is the suite's seed
    starts = {by_draw[("gain", s)][0]["faults"][0]["start"] for s in (0, 1, 2)}
    values = {by_draw[("gain", s)][0]["faults"][0]["value"] for s in (0, 1, 2)}
    assert len(starts) == 3 and len(values) == 3  # each seed draws anew
    assert all(0.2 <= s <= 0.4 for s in starts) and all(0.3 <= v <= 0.7 for v in values)


def test_controller_model_kept_from_the_scenario(tmp_path):
    jaco = str(SCENARIOS / "jaco" / "gain50_joint2.yaml")
    suite = load_suite(tiny_suite(tmp_path, scenarios={
        "jaco": {"file": jaco, "overrides": {"duration": 0.2, "metrics.steady_state_from": 0.1},
                 "tier": "medium"}}))
    assert {p.scenario.controller.model.kind for p in suite.points} == {"mujoco"}


def test_report_numbers_equal_a_recomputation_from_results_csv(done):
    suite_path, out = done
    spec = load_suite(suite_path).spec
    rows = read_results(out / "results.csv")
    summary = json.loads((out / "summary.json").read_text())
    report = (out / "report.md").read_text()
    assert len(rows) == 2 * 2 * 3
    for row in rows:  # the failure flag is the documented rule
        bound_broken = not row["norm.max_steady_error"] <= spec.failure_bound
        assert row["failed"] == (row["status"] != "ok" or bound_broken)
    metric = spec.primary
    for s in ("gain", "healthy"):
        values = {}
        for c in ("smc", "fsmc"):
            runs = [r for r in rows if r["scenario"] == s and r["controller"] == c]
            x = [r[metric] for r in runs if not r["failed"] and math.isfinite(r[metric])]
            values[c] = {r["seed"]: r[metric] for r in runs
                         if not r["failed"] and math.isfinite(r[metric])}
            cell = summary["cells"][s][c][metric]
            assert cell["mean"] == pytest.approx(np.mean(x), rel=1e-12)
            if np.ptp(x) > 0:
                ci = sst.bootstrap((np.asarray(x),), np.mean, n_resamples=500,
                                   method="percentile",
                                   rng=bstats._rng(spec.stats_seed, s, c, metric))
                assert cell["low"] == pytest.approx(ci.confidence_interval.low, rel=1e-12)
                assert cell["high"] == pytest.approx(ci.confidence_interval.high, rel=1e-12)
                assert f"{format_value(np.mean(x))} [{format_value(cell['low'])}" in report
            else:
                assert cell["low"] == cell["high"] == cell["mean"]
            failures = sum(r["failed"] for r in runs)
            ci = sst.binomtest(failures, len(runs)).proportion_ci(method="exact")
            assert summary["failures"][s][c]["high"] == pytest.approx(ci.high)
        seeds = sorted(set(values["smc"]) & set(values["fsmc"]))
        test = summary["tests"][s][metric]["fsmc"]
        a = [values["fsmc"][k] for k in seeds]
        b = [values["smc"][k] for k in seeds]
        if s == "gain":  # random draws: pairs that differ
            assert len(seeds) >= 2 and np.ptp(a) > 0
            assert test["p"] == pytest.approx(sst.wilcoxon(a, b).pvalue)
        else:  # deterministic: one run repeated, no p
            assert np.ptp(a) == np.ptp(b) == 0 and test["p"] is None
        assert test["p_holm"] == test["p"]  # one comparison: Holm leaves it
    # The ranking: mean rank over (scenario, seed) blocks, failures worst.
    ranks = []
    for s in ("gain", "healthy"):
        for seed in (0, 1, 2):
            block = [next(r for r in rows if r["scenario"] == s and r["seed"] == seed
                          and r["controller"] == c) for c in ("smc", "fsmc")]
            ranks.append(sst.rankdata([math.inf if r["failed"] else r[metric]
                                       for r in block]))
    mean = np.mean(ranks, axis=0)
    assert summary["ranking"]["mean_rank"] == {"smc": mean[0], "fsmc": mean[1]}


def test_resume_runs_nothing_and_keeps_the_tables(done, tmp_path, monkeypatch):
    suite_path, out = done
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    before = {n: (copy / n).read_bytes() for n in ("runs.csv", "results.csv")}

    def refuse(job):
        raise AssertionError("a done run ran again")

    monkeypatch.setattr(sweep_mod, "_run_job", refuse)
    run_benchmark(load_suite(suite_path), copy, workers=1)
    assert {n: (copy / n).read_bytes() for n in before} == before


def test_resume_refuses_runs_scored_otherwise(done, tmp_path):
    _, out = done
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    other = tiny_suite(tmp_path, recovery={"band": 0.1, "dwell": 0.1, "window": 0.3})
    with pytest.raises(UserError, match="scored with recovery"):
        run_benchmark(load_suite(other), copy, workers=1)


def test_resume_runs_only_the_missing_rows(done, tmp_path):
    suite_path, out = done
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    lines = (copy / "runs.csv").read_text().splitlines(keepends=True)
    (copy / "runs.csv").write_text("".join(lines[:-3]))  # three runs lost
    run_benchmark(load_suite(suite_path), copy, workers=1)
    assert (copy / "runs.csv").read_bytes() == (out / "runs.csv").read_bytes()
    assert (copy / "results.csv").read_bytes() == (out / "results.csv").read_bytes()


@pytest.mark.filterwarnings("error")
def test_degenerate_data_gives_notes_not_nan(done):
    _, out = done
    summary = json.loads((out / "summary.json").read_text())
    healthy = summary["cells"]["healthy"]
    for c in ("smc", "fsmc"):  # a deterministic scenario: three equal runs
        cell = healthy[c]["norm.iae"]
        assert cell["note"] == "all equal" and cell["low"] == cell["high"] == cell["mean"]
        assert healthy[c]["norm.recovery_time"]["missing"] == 3  # no fault: nothing to recover
    assert bstats.interval([2.5], 100, np.random.default_rng(0))["note"] == "one value"
    assert bstats.paired([1.0, 2.0], [1.0, 2.0]) == {"n": 2, "p": 1.0, "note": "identical"}
    assert bstats.paired([1.0, 1.0], [2.0, 2.0])["note"] == "deterministic"
    assert summary["tests"]["healthy"]["norm.iae"]["fsmc"]["p"] is None  # no independent pairs
    rows = [{"scenario": "s", "seed": k, "controller": c, "failed": False, "m": 1.0}
            for k in range(3) for c in ("a", "b", "c")]
    tied = bstats.ranking(rows, ["a", "b", "c"], "m")
    assert tied["note"] == "every block tied" and tied["mean_rank"] == dict.fromkeys("abc", 2.0)
    assert bstats.failure_rate(0, 5)["low"] == 0.0


def test_holm_against_its_definition():
    p = [0.01, 0.04, 0.03, None]
    # sorted 0.01, 0.03, 0.04 -> 3*0.01, max(0.03, 2*0.03), max(0.06, 1*0.04)
    assert bstats.holm(p) == pytest.approx([0.03, 0.06, 0.06, None])


def test_friedman_is_scipys_on_the_ranks():
    rng = np.random.default_rng(3)
    rows = [{"scenario": "s", "seed": k, "controller": c, "failed": c == "c" and k == 0,
             "m": float(rng.normal())} for k in range(6) for c in ("a", "b", "c")]
    out = bstats.ranking(rows, ["a", "b", "c"], "m")
    table = [[math.inf if r["failed"] else r["m"] for r in rows[3 * k: 3 * k + 3]]
             for k in range(6)]
    assert out["p"] == pytest.approx(sst.friedmanchisquare(*np.array(table).T).pvalue)


def test_recovery_and_integrals_against_their_definitions():
    dt = 0.01
    t = np.arange(0, 3, dt)
    # Error 0 before the onset at 1 s, a jump to 1 decaying as exp(-(t-1)/0.2) after.
    x = np.where(t >= 1.0, np.exp(-(t - 1.0) / 0.2), 0.0)
    out = recovery(t, x, [1.0], band=0.1, dwell=0.5, window=0.3)
    # exp(-τ/0.2) ≤ 0.1 from τ = 0.2 ln 10 = 0.4605, on the sample grid: 0.47.
    assert out["recovery_time"] == pytest.approx(0.47, abs=1e-9)
    assert out["peak_error"] == 1.0
    # A bump back out of the band within the dwell delays the recovery past it.
    bumped = x.copy()
    bumped[(t > 1.6) & (t < 1.7)] = 0.5
    assert recovery(t, bumped, [1.0], 0.1, 0.5, 0.3)["recovery_time"] == pytest.approx(0.7)
    assert recovery(t, np.ones_like(t), [1.0], 0.1, 0.5, 0.3)["recovery_time"] == math.inf
    assert math.isnan(recovery(t, x, [], 0.1, 0.5, 0.3)["recovery_time"])
    i = integrals(t, x, dt, 1.0)
    assert i["iae"] == pytest.approx(x.sum() * dt)
    assert i["ise"] == pytest.approx((x**2).sum() * dt)
    assert i["itae"] == pytest.approx(0.04, rel=0.1)  # ∫ τ e^{-τ/0.2} dτ = 0.2² = 0.04


def test_end_effector_error_is_zero_on_the_reference_and_the_chord_off_it(done):
    suite_path, _ = done
    point = load_suite(suite_path).points[0]
    from fsmc_mj.benchmark.measures import end_effector_error
    from fsmc_mj.core.result import RunResult

    n = 5
    arrays = {k: np.zeros((n, 2)) for k in ("q", "qdot", "q_ref", "qdot_ref", "qddot_ref",
                                              "e", "edot", "tau_cmd", "tau_applied", "s",
                                              "disturbance", "fault_gain", "fault_offset")}
    arrays["q_ref"][:, 0] = 0.3
    arrays["q"][:, 0] = 0.3
    arrays["q"][2:, 0] = 0.3 + 0.2  # joint1 off by 0.2 rad, the tip at radius r: 2 r sin 0.1
    run = RunResult(t=np.arange(n) * 0.01, **arrays)
    err = end_effector_error(point.scenario, run)
    import mujoco

    from fsmc_mj.core.plant import build_model

    model = build_model(point.scenario)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    data.qpos[:] = 0.0
    data.qpos[model.joint("joint1").qposadr[0]] = 0.3
    mujoco.mj_kinematics(model, data)
    arm = data.site("tip").xpos - data.joint("joint1").xanchor
    axis = data.joint("joint1").xaxis
    radius = np.linalg.norm(arm - np.dot(arm, axis) * axis)  # off the rotation axis
    assert err["max_error"] == pytest.approx(2 * radius * math.sin(0.1), rel=1e-6)


def test_an_invalid_scenario_file_is_named_at_its_own_line(tmp_path):
    (tmp_path / "bad_scenario.yaml").write_text(
        "name: x\nduration: 1.0\ncontroller: {kind: fsmc, alpha: 1.5}\n")
    suite = tiny_suite(tmp_path, scenarios={"x": {"file": "bad_scenario.yaml", "tier": "easy"}})
    code, _, err = cli("benchmark", suite, "--out", tmp_path / "out")
    assert code == 2 and "scenarios.x.file: scenario x: " in err
    assert f"{tmp_path / 'bad_scenario.yaml'}:3: controller.alpha: must be in (0, 1)" in err


@pytest.mark.parametrize(("changes", "expected"), [
    ({"controllers": {"smc": {"kind": "smc", "bogus": 1}, "fsmc": {"kind": "fsmc"}}},
     "bogus"),
    ({"scenarios": {"x": {"file": "nowhere.yaml", "tier": "easy"}}}, "no such scenario file"),
    ({"scenarios": {"x": {"file": CGF, "tier": "extreme"}}}, "tier"),
    ({"reference": "pd"}, "reference"),
    ({"primary": "norm.nothing"}, "no metric"),
    ({"scenarios": {"x": {"file": CGF, "tier": "easy", "random": [
        {"key": "faults.9.start", "distribution": "uniform", "low": 0.1, "high": 0.2}]}}},
     "scenarios.x.random: controller smc on scenario x, seed 0: --set faults.9.start: "
     "faults.9 does not exist"),
])
def test_bad_suites_are_one_line_and_write_nothing(tmp_path, changes, expected):
    suite = tiny_suite(tmp_path, **changes)
    out = tmp_path / "out"
    code, _, err = cli("benchmark", suite, "--out", out)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and expected in err and "suite.yaml" in err
    assert not out.exists()


def test_cli_end_to_end_on_the_quick_suite(tmp_path):
    out = tmp_path / "quick"
    code, _, err = cli("benchmark", ROOT / "benchmarks" / "suites" / "quick.yaml",
                            "--out", out, "--workers", "2", "--quick")
    assert code == 0, err
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") >= 3 and "http" not in page
    header = (out / "results.csv").read_text().splitlines()[0].split(",")
    for column in ("controller", "scenario", "tier", "seed", "status", "failed",
                   "norm.iae", "ee.max_error", "scenario_sha", "suite_sha", "git_commit"):
        assert column in header
    assert (out / "results.parquet").is_file()


def test_rows_keep_the_core_metrics_and_add_the_benchmarks(done):
    """A row's core metrics are `simulate`'s for its scenario alone (the batched engine and
    the added columns change none), and the added ones follow their definitions."""
    import json as json_mod

    from fsmc_mj.core.metrics import flatten_metrics
    from fsmc_mj.core.sim import simulate

    suite_path, out = done
    suite = load_suite(suite_path)
    rows = {r["run_id"]: r for r in read_results(out / "results.csv")}
    point = next(p for p in suite.points if p.values["scenario"] == "gain")
    run = simulate(point.scenario)
    row = rows[point.run_id]
    for key, text in flatten_metrics(run.metrics).items():
        assert row[key] == json_mod.loads(text) or (math.isnan(row[key])
                                                    and math.isnan(json_mod.loads(text))), key
    dt = point.scenario.period
    norm = np.linalg.norm(run.e, axis=1)
    assert row["norm.iae"] == pytest.approx(norm.sum() * dt, rel=1e-12)
    assert row["joint2.ise"] == pytest.approx((run.e[:, 1] ** 2).sum() * dt, rel=1e-12)
    assert row["arm.effort"] == pytest.approx(row["joint1.control_energy"]
                                              + row["joint2.control_energy"], rel=1e-9)
    limit = np.asarray(point.scenario.plant.torque_limit)
    saturated = (np.abs(run.tau_cmd) >= limit * (1 - 1e-9)).any(axis=1).sum() * dt
    assert row["arm.time_at_torque_limit"] == pytest.approx(saturated)


TUNING = {"trials": 2, "seeds": [50], "space": {"smc": {"k": [1.0, 20.0]},
                                                 "fsmc": {"K": [1.0, 10.0]}}}


def test_tuning_gives_every_law_the_same_budget_on_seeds_kept_apart(tmp_path, monkeypatch):
    from fsmc_mj.benchmark.tune import tune

    suite = load_suite(tiny_suite(tmp_path, tuning=TUNING))
    out = tmp_path / "out"
    tuned = tune(suite, out, workers=2)
    _, rows = sweep_mod.read_table(out / "tuning.csv")
    for c in ("smc", "fsmc"):  # trials × scenarios × seeds runs each, on the tuning seeds
        mine = [r for r in rows if r["controller"] == c]
        assert len(mine) == 2 * 2 * 1 and {r["seed"] for r in mine} == {50}
        scores = {}
        for trial in (0, 1):  # J = failures + m/(1+m), recomputed from the table
            runs = [r for r in mine if r["trial"] == trial]
            bad = [not (r["status"] == "ok" and r["norm.max_steady_error"] <= 2.0)
                   for r in runs]
            ok = [r["norm.iae"] for r, b in zip(runs, bad, strict=True) if not b]
            m = float(np.mean(ok)) if ok else 0.0
            scores[trial] = sum(bad) + m / (1 + m)
        best = min(scores, key=scores.get)
        record = yaml.safe_load((out / "tuned.yaml").read_text())["controllers"][c]
        assert record["trial"] == best and record["objective"] == pytest.approx(scores[best])
        assert tuned[c] == record["section"]
    key = {"smc": "k", "fsmc": "K"}
    evaluated = load_suite(suite.path, controllers=tuned)
    for p in evaluated.points:  # the evaluation runs use the tuned value
        got = getattr(p.scenario.controller, key[p.values["controller"]])
        assert got[0] == tuned[p.values["controller"]][key[p.values["controller"]]]
    before = (out / "tuning.csv").read_bytes()
    monkeypatch.setattr(sweep_mod, "_run_job", lambda job: pytest.fail("ran again"))
    assert tune(suite, out, workers=1) == tuned  # a rerun replays the table
    assert (out / "tuning.csv").read_bytes() == before


@pytest.mark.parametrize(("tuning", "expected"), [
    ({**TUNING, "space": {"smc": {"k": [1.0, 20.0]}}}, "same budget"),
    ({**TUNING, "seeds": [1, 50]}, "kept apart"),
    ({**TUNING, "space": {"smc": {"k": [5.0, 1.0]}, "fsmc": {"K": [1.0, 2.0]}}}, "low < high"),
    ({**TUNING, "space": {"smc": {"kk": [1.0, 2.0]}, "fsmc": {"K": [1.0, 2.0]}}},
     "tuning.space.smc"),
    ({**TUNING, "space": {"smc": {"k": [1.0, 2.0]}, "fsmc": {"alpha": [0.5, 2.0]}}},
     "alpha"),
])
def test_bad_tuning_is_one_line(tmp_path, tuning, expected):
    code, _, err = cli("benchmark", tiny_suite(tmp_path, tuning=tuning), "--tune",
                       "--out", tmp_path / "out")
    assert code == 2 and expected in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out").exists()


DIAGNOSIS = {"observer": "momentum", "settle": 0.1}


def diagnosis_suite(directory: Path, **changes) -> Path:
    """The tiny suite, 0.4 s runs on two seeds, every controller passive and active."""
    short = {**SHORT, "duration": 0.4, "metrics.steady_state_from": 0.3}
    base = yaml.safe_load(tiny_suite(directory).read_text())
    for entry in base["scenarios"].values():
        entry["overrides"] = {**entry["overrides"], **short}
    base["scenarios"]["gain"]["random"][0].update(low=0.1, high=0.2)
    base.update(seeds=[0, 1], diagnosis=DIAGNOSIS, compare_active=True)
    return tiny_suite(directory, **{**base, **changes})


@pytest.fixture(scope="module")
def diagnosed(tmp_path_factory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("bench-diagnosis")
    suite = diagnosis_suite(base)
    out = base / "out"
    run_benchmark(load_suite(suite), out, workers=2)
    return suite, out


def test_passive_and_active_entries_share_the_draws(tmp_path):
    suite = load_suite(diagnosis_suite(tmp_path))
    assert list(suite.spec.entries) == ["smc", "smc-ftc", "fsmc", "fsmc-ftc"]
    by_draw: dict[tuple[str, int, str], dict] = {}
    for p in suite.points:
        resolved = p.scenario.resolved()
        resolved.pop("name")
        active = resolved["diagnosis"].pop("active")
        assert active == p.values["controller"].endswith("-ftc")
        assert resolved["diagnosis"]["settle"] == DIAGNOSIS["settle"]
        key = (p.values["scenario"], p.values["seed"],
               p.values["controller"].removesuffix("-ftc"))
        assert by_draw.setdefault(key, resolved) == resolved  # same draws, same controller
    assert len(by_draw) == 2 * 2 * 2
    starts = {by_draw[("gain", s, "smc")]["faults"][0]["start"] for s in (0, 1)}
    assert len(starts) == 2  # each seed draws anew


def test_diagnosis_columns_are_the_runs_own_scores(diagnosed):
    from fsmc_mj.core.metrics import flatten_metrics
    from fsmc_mj.core.sim import simulate

    suite_path, out = diagnosed
    suite = load_suite(suite_path)
    rows = {r["run_id"]: r for r in read_results(out / "results.csv")}
    assert len(rows) == 2 * 4 * 2
    for point in suite.points:
        if point.values["scenario"] != "gain" or point.values["seed"] != 1:
            continue
        run = simulate(point.scenario)
        own = flatten_metrics({"diagnosis": run.metrics["diagnosis"]})
        row = rows[point.run_id]
        assert own.keys() <= row.keys() and "diagnosis.fault1.delay" in own
        for key, text in own.items():
            value = json.loads(text)
            assert row[key] == value or (value != value and row[key] != row[key]), key
        assert row["diagnosis.fault0.joint"] == 1 and row["diagnosis.fault1.joint"] == 2


def test_diagnosis_report_equals_a_recomputation_from_results_csv(diagnosed):
    suite_path, out = diagnosed
    spec = load_suite(suite_path).spec
    rows = read_results(out / "results.csv")
    summary = json.loads((out / "summary.json").read_text())["diagnosis"]
    report = (out / "report.md").read_text()
    assert "## hard: gain, fault diagnosis" in report
    for c in spec.entries:
        runs = [r for r in rows if r["scenario"] == "gain" and r["controller"] == c
                and r["status"] == "ok"]
        faults = [{k.split(".")[2]: v for k, v in r.items() if k.startswith(f"diagnosis.{f}.")}
                  for r in runs for f in ("fault0", "fault1")]
        observable = [f for f in faults if f["observable"]]
        detected = [f for f in faults if f["detected"]]
        cell = summary["gain"][c]
        assert (cell["detection"]["k"], cell["detection"]["n"]) == (
            sum(f["detected"] for f in observable), len(observable))
        assert len(observable) > 0
        ci = sst.binomtest(cell["detection"]["k"], len(observable)).proportion_ci(
            method="exact")
        assert cell["detection"]["low"] == pytest.approx(ci.low)
        assert (cell["isolation"]["k"], cell["isolation"]["n"]) == (
            sum(f["isolated"] == f["joint"] for f in detected), len(detected))
        delays = [f["delay"] for f in detected]
        assert cell["delay"]["mean"] == pytest.approx(np.mean(delays), rel=1e-12)
        if np.ptp(delays) > 0:  # the cell's generator draws the delay's interval first
            boot = sst.bootstrap((np.asarray(delays),), np.mean, n_resamples=500,
                                 method="percentile",
                                 rng=bstats._rng(spec.stats_seed, "gain", c, "diagnosis"))
            assert cell["delay"]["low"] == pytest.approx(boot.confidence_interval.low)
            assert (f"{format_value(np.mean(delays))} [{format_value(cell['delay']['low'])}"
                    in report)
        errors = [f["rho_error"] for f in faults if math.isfinite(f["rho_error"])]
        assert cell["rho_error"]["mean"] == pytest.approx(np.mean(errors), rel=1e-12)
        healthy = [r["diagnosis.false_alarms_per_s"] for r in rows
                   if r["scenario"] == "healthy" and r["controller"] == c]
        assert summary["healthy"][c]["false_alarms_per_s"]["mean"] == pytest.approx(
            np.mean(healthy))
        assert summary["healthy"][c]["detection"]["n"] == 0  # no fault to detect


@pytest.mark.parametrize(("changes", "expected"), [
    ({"diagnosis": None}, "compare_active: comparing passive and active FTC needs"),
    ({"diagnosis": {**DIAGNOSIS, "active": True}}, "diagnosis.active: compare_active runs"),
    ({"diagnosis": {"observer": "momentum", "gain": 5000}}, "diagnosis.gain"),
    ({"diagnosis": {"observer": "sonar"}}, "observer"),
    ({"controllers": {"smc": {"kind": "smc"}, "smc-ftc": {"kind": "smc"}}},
     "'smc-ftc' is the name of the active entry of 'smc'"),
])
def test_bad_diagnosis_suites_are_one_located_line(tmp_path, changes, expected):
    suite = diagnosis_suite(tmp_path, **changes)
    if changes.get("controllers"):
        data = yaml.safe_load(suite.read_text())
        data["reference"] = "smc"
        suite.write_text(yaml.safe_dump(data, sort_keys=False))
    code, _, err = cli("benchmark", suite, "--out", tmp_path / "out")
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and expected in err and "suite.yaml:" in err, err
    assert not (tmp_path / "out").exists()


def _rising_at_quiet(a: np.ndarray, quiet: np.ndarray, h: float) -> int:
    """False alarms of a fixed threshold h, counted sample by sample as `Scores` does."""
    from fsmc_mj.core.diagnosis import Threshold

    detector, last, count = Threshold((1,), level=np.array([h])), False, 0
    for value, q in zip(a, quiet, strict=True):
        alarm = bool(detector(np.array([value]), np.zeros(1))[0])
        count += int(alarm and not last and q)
        last = alarm
    return count


def test_the_smallest_threshold_meeting_a_rate_on_synthetic_residuals():
    from fsmc_mj.benchmark.calibration import Edges

    rng = np.random.default_rng(3)
    runs = [(np.abs(rng.normal(0.0, 1.0, 400)), np.arange(400) >= 50, 1e-2) for _ in range(3)]
    edges = Edges.of(runs)
    assert edges.time == pytest.approx(3 * 350 * 1e-2)
    grid = np.linspace(0.0, 4.0, 81)
    brute = [sum(_rising_at_quiet(a, q, h) for a, q, _ in runs) for h in grid]
    assert edges.count(grid).tolist() == brute
    values = np.unique(np.concatenate([a for a, _, _ in runs]))
    for target in (0.5, 3.0, 10.0):
        h0 = edges.smallest(target)
        allowed = target * edges.time
        above = [h0, *(h for h in grid if h > h0), *values[values > h0][:50]]
        assert all(sum(_rising_at_quiet(a, q, h) for a, q, _ in runs) <= allowed
                   for h in above)
        below = values[values < h0].max()  # the count is constant on [below, h0)
        assert sum(_rising_at_quiet(a, q, below) for a, q, _ in runs) > allowed


def test_calibrated_thresholds_give_the_stated_rate_on_the_calibration_runs(tmp_path):
    from fsmc_mj.benchmark.calibration import calibrate
    from fsmc_mj.core.scenario import load_scenario
    from fsmc_mj.core.sim import simulate

    rate = 20.0
    suite = load_suite(diagnosis_suite(tmp_path, compare_active=False, seeds=[0],
                                       diagnosis_calibration={"seeds": [7, 8],
                                                              "false_alarm_rate": rate}))
    calibrated, record, _ = calibrate(suite)
    h0 = record["threshold"]
    assert record["runs"] == 2 * 2 * 2 and all(h > 0 for h in h0)
    assert all(list(p.scenario.diagnosis.threshold) == h0 for p in calibrated.points)
    # The calibration runs again with h0: the core scores count the rate stated.
    healthy = suite.expand(suite.controllers, [7, 8], healthy=True)
    alarms = 0
    for point in healthy:
        assert not point.scenario.faults and not point.scenario.diagnosis.active
        scenario = load_scenario(point.scenario.source_path,
                                 [*point.overrides, f"diagnosis.threshold={json.dumps(h0)}"])
        alarms += simulate(scenario).metrics["diagnosis"]["false_alarms"]
    assert alarms > 0  # a rate this high is reached: the thresholds are not trivially large
    assert alarms / record["quiet_time"] == pytest.approx(sum(record["rate"]))
    assert sum(record["rate"]) <= rate


def test_peak_residual_decides_the_passive_detection(diagnosed):
    _, out = diagnosed
    rows = [r for r in read_results(out / "results.csv")
            if r["scenario"] == "gain" and not r["controller"].endswith("-ftc")]
    threshold = 5.0  # the diagnosis section's default fixed threshold
    for row in rows:
        for f in ("fault0", "fault1"):
            peak = row[f"diagnosis.{f}.peak_residual"]
            assert row[f"diagnosis.{f}.detected"] == (peak > threshold), (row["run_id"], f)


def test_auc_of_a_perfect_separation_is_one_and_of_chance_one_half():
    from fsmc_mj.benchmark.calibration import Edges, auc, roc

    rng = np.random.default_rng(5)
    healthy = [(rng.uniform(0.0, 1.0, 300), np.arange(300) >= 20, 1e-3) for _ in range(2)]
    edges = [Edges.of(healthy), Edges.of(healthy)]
    record = {"false_alarm_rate": 50.0}
    rows = [{"controller": "law", "status": "ok", "diagnosis.fault0.peak_residual": p,
             "diagnosis.fault0.joint": 1 + i % 2} for i, p in enumerate(rng.uniform(2, 3, 10))]
    curve = roc(record, {"all": edges, "law": edges}, rows, ["law"])["law"]
    assert curve["auc"] == 1.0 and curve["faults"] == 10
    assert max(curve["false_alarm_rate"]) > 0 and min(curve["detection"]) == 1.0
    assert auc(np.array([0.5, 1.0]), np.array([0.5, 1.0])) == pytest.approx(0.5)
    assert auc(np.array([1.0, 1.0]), np.array([0.0, 1.0])) == pytest.approx(0.0)


@pytest.mark.parametrize(("changes", "expected"), [
    ({"diagnosis_calibration": {"seeds": [1, 9]}},
     "diagnosis_calibration.seeds: seeds [1] are evaluation seeds too"),
    ({"diagnosis_calibration": {"seeds": [9]}, "diagnosis": {**DIAGNOSIS, "threshold": 3.0},
      "compare_active": False}, "diagnosis.threshold: diagnosis_calibration sets"),
    ({"diagnosis_calibration": {"seeds": [9]}, "diagnosis": {**DIAGNOSIS, "detector": "cusum"},
      "compare_active": False}, "diagnosis.detector: the calibration sets a fixed threshold"),
    ({"diagnosis_calibration": {"seeds": [9], "false_alarm_rate": 0}},
     "diagnosis_calibration.false_alarm_rate"),
])
def test_bad_calibrations_are_one_located_line(tmp_path, changes, expected):
    code, _, err = cli("benchmark", diagnosis_suite(tmp_path, **changes), "--out",
                       tmp_path / "out")
    assert code == 2 and expected in err and len(err.strip().splitlines()) == 1, err
    assert "suite.yaml:" in err and not (tmp_path / "out").exists()


def test_a_signal_while_the_report_is_written_leaves_no_report_and_a_rerun_writes_it(
        done, tmp_path, monkeypatch):
    import signal

    from fsmc_mj.benchmark import study
    from fsmc_mj.core.interrupts import Interrupted

    suite_path, finished = done
    out = tmp_path / "out"
    shutil.copytree(finished, out)
    results = (out / "results.csv").read_bytes()

    def cut(*args, **kwargs):
        (out / "report.md").write_text("half")  # what it had written when the signal came
        raise Interrupted(signal.SIGTERM)

    monkeypatch.setattr(study, "write_report", cut)
    code, _, err = cli("benchmark", suite_path, "--out", out, "--workers", "1")
    assert code == 128 + signal.SIGTERM
    assert f"interrupted: the finished runs are kept in {out / 'runs.csv'}" in err
    assert not any((out / name).exists() for name in study.DERIVED)
    assert (out / "runs.csv").is_file()
    monkeypatch.undo()
    run_benchmark(load_suite(suite_path), out, workers=1)  # nothing to run: the outputs again
    assert (out / "results.csv").read_bytes() == results and (out / "report.html").is_file()
