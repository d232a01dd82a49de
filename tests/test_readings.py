"""Fault-model readings: each changes the run in the documented way, and only that."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fsmc_mj import load_scenario, paper, simulate
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.faults import ModelFaults, with_model_faults
from fsmc_mj.paper import report as paper_report
from fsmc_mj.paper import sensitivity
from tests.conftest import SCENARIOS, base_scenario

CGF60 = SCENARIOS / "paper" / "cgf_60.yaml"
SHORT = ["duration=1.0", "metrics.steady_state_from=0.5"]


def _run(*overrides: str, path=CGF60):
    return simulate(load_scenario(path, [*SHORT, *overrides]))


def _both(key: str, value: str) -> list[str]:
    return [f"faults.0.{key}={value}", f"faults.1.{key}={value}"]


@pytest.fixture(scope="module")
def smc_applied():
    return _run("controller.kind=smc")


def test_rho_in_the_model_applies_the_command_whole_and_keeps_a_computed_torque_motion(
        smc_applied):
    model = _run("controller.kind=smc", *_both("rho_on", "model"))
    # The actuator is healthy: applied torque = command, gain 1.
    assert np.array_equal(model.tau_applied, model.tau_cmd)
    assert np.all(model.fault_gain == 1.0)
    # M0 = ρM, B0 = ρB, G0 = ρG: an SMC's command is ρ times the healthy one, so the
    # plant sees the same torque as under ρ on the applied torque.
    assert np.allclose(model.tau_cmd, 0.4 * smc_applied.tau_cmd, rtol=1e-9, atol=1e-9)
    assert np.allclose(model.q, smc_applied.q, rtol=0, atol=1e-9)
    assert np.all(smc_applied.fault_gain == 0.4)
    assert not np.allclose(smc_applied.tau_applied, smc_applied.tau_cmd)


def test_rho_on_both_scales_model_and_torque(smc_applied):
    both = _run("controller.kind=smc", *_both("rho_on", "both"))
    assert np.all(both.fault_gain == 0.4)
    assert np.allclose(both.tau_applied, 0.4 * both.tau_cmd, rtol=1e-12, atol=1e-9)
    # The plant sees ρ² u: not the applied-torque reading's motion.
    assert np.abs(both.q - smc_applied.q).max() > 1e-2


def test_rho_in_the_model_changes_a_law_with_a_model_bound_gain():
    applied = _run("controller.kind=template_smc")
    model = _run("controller.kind=template_smc", *_both("rho_on", "model"))
    assert np.array_equal(model.tau_applied, model.tau_cmd)
    # Γ is computed from M0 − M, which ρ enlarges: the motion changes.
    assert np.abs(model.q - applied.q).max() > 1e-2


def test_model_reading_follows_the_fault_window():
    doc = base_scenario(controller={"kind": "smc"}, faults=[
        {"joint": "joint1", "kind": "gain", "value": 0.5, "start": 0.5, "end": 1.0,
         "rho_on": "model"}])
    healthy = simulate(load_scenario(base_scenario(controller={"kind": "smc"})))
    faulty = simulate(load_scenario(doc))
    before, during = faulty.t < 0.5 - 1e-9, (faulty.t >= 0.5 - 1e-9) & (faulty.t < 1.0 - 1e-9)
    assert np.array_equal(faulty.tau_cmd[before], healthy.tau_cmd[before])
    assert np.allclose(faulty.tau_applied, faulty.tau_cmd)
    # Only joint 1's row of the model is scaled: its command halves at the onset.
    k = int(np.argmax(during))
    assert faulty.tau_cmd[k, 0] == pytest.approx(0.5 * healthy.tau_cmd[k, 0], rel=1e-9)
    assert faulty.tau_cmd[k, 1] == pytest.approx(healthy.tau_cmd[k, 1], rel=1e-9)


def test_default_reading_leaves_the_controller_unwrapped():
    scenario = load_scenario(CGF60)
    sentinel = object()
    assert with_model_faults(sentinel, scenario.faults) is sentinel  # type: ignore[arg-type]
    varied = load_scenario(CGF60, _both("rho_on", "model"))
    from fsmc_mj.core.controllers import make_controller

    wrapped = with_model_faults(make_controller(varied.controller, 0.001), varied.faults)
    assert isinstance(wrapped, ModelFaults)


def test_offset_on_the_command_passes_through_the_gain():
    mixed = [{"joint": j, "kind": "mixed", "gain": 0.5, "offset": 40.0} for j in
             ("joint1", "joint2")]
    applied = simulate(load_scenario(base_scenario(controller={"kind": "smc"}, faults=mixed)))
    on_command = simulate(load_scenario(base_scenario(
        controller={"kind": "smc"}, faults=[{**f, "offset_on": "command"} for f in mixed])))
    assert np.allclose(applied.tau_applied, 0.5 * applied.tau_cmd + 40.0, atol=1e-9)
    assert np.allclose(on_command.tau_applied, 0.5 * (on_command.tau_cmd + 40.0), atol=1e-9)
    # A pure offset (ρ = 1) is the same run under both readings (Table 2).
    cdf = SCENARIOS / "paper" / "cdf_50.yaml"
    a = _run(path=cdf)
    b = _run(*_both("offset_on", "command"), path=cdf)
    assert np.array_equal(a.q, b.q)


def test_cgf_reading_maps_the_column_to_rho():
    remaining = paper.Reading(cgf="remaining")
    cell = paper.Cell("table1", "CGF60", "smc")
    assert paper.reading_overrides(cell, remaining) == ["faults.0.value=0.6",
                                                        "faults.1.value=0.6"]
    assert paper.reading_overrides(paper.Cell("table2", "CDF50", "smc"), remaining) == []
    assert paper.reading_overrides(paper.Cell("hardware", "GAIN80", "smc"), remaining) == []
    assert paper.reading_overrides(cell, paper.Reading()) == []
    profile = paper.Profile(name="x", reading=paper.READINGS["cgf_remaining+rho_model"])
    assert paper.cell_overrides(cell, profile) == [
        "controller.kind=smc", "faults.0.rho_on=model", "faults.0.value=0.6",
        "faults.1.rho_on=model", "faults.1.value=0.6"]
    offset = paper.cell_overrides(paper.Cell("table2", "CDF50", "fsmc"),
                                  paper.Profile(name="x", reading=paper.READINGS["offset_command"]))
    assert offset[1:] == ["faults.0.offset_on=command", "faults.1.offset_on=command"]


def test_every_named_reading_is_a_valid_scenario_in_every_profile():
    for name in paper.profile_names():
        profile = paper.load_profile(name)
        for reading in paper.READINGS.values():
            varied = profile.model_copy(update={"reading": reading})
            for cell in paper.all_cells():
                load_scenario(paper.paper_dir() / f"{cell.scenario}.yaml",
                              paper.cell_overrides(cell, varied))


@pytest.mark.parametrize(("overrides", "message"), [
    (["faults.0.rho_on=mod"], "--set faults.0.rho_on=mod: must be 'applied', 'model' "
                              "or 'both'"),
    (["faults.0.offset_on=command"], "--set faults.0.offset_on=command: unknown key: "
                                     "'offset_on' is a key of kind 'offset' or 'mixed'"),
    (["faults.0.rho_on=model", "faults.0.when=e1 > 0"], "needs a time window"),
])
def test_bad_reading_values_are_one_line_errors(overrides, message):
    with pytest.raises(UserError) as info:
        load_scenario(CGF60, overrides)
    text = str(info.value)
    assert message in text and "\n" not in text


def test_intermittent_model_reading_is_refused():
    doc = base_scenario(faults=[{"joint": "joint1", "kind": "intermittent", "period": 1.0,
                                 "duty": 0.5, "fault": {"kind": "gain", "value": 0.5,
                                                        "rho_on": "model"}}])
    with pytest.raises(UserError, match="rho_on: applied"):
        load_scenario(doc)


def test_unknown_reading_name():
    with pytest.raises(UserError, match="unknown reading 'nope'"):
        paper.reading_named("nope")
    assert paper.reading_name(paper.Reading(rho_on="both")) == "rho_both"


def test_distance_is_the_geometric_mean_of_ratios():
    expected = paper.load_expected()
    values = {"table1.CGF60.SMC.joint1": 0.073 * 4, "table1.CGF60.SMC.joint2": 0.074 / 4}
    assert sensitivity.distance(values, expected) == pytest.approx(4.0)
    values["table1.CGF60.SMC.joint2"] = math.inf
    assert sensitivity.distance(values, expected) == pytest.approx(math.sqrt(4 * 100))
    results = {"a": {"table2.CDF50.SMC.joint1": 0.22}, "b": {"table2.CDF50.SMC.joint1": 0.11}}
    assert [n for n, _ in sensitivity.ranking(results, expected)] == ["b", "a"]


def test_readings_markdown_marks_identical_readings():
    expected = paper.load_expected()
    base = {"table1.CGF60.SMC.joint1": 0.146, "table2.CDF50.SMC.joint1": 0.11}
    results = {name: dict(base) for name in paper.READINGS}
    results["rho_both"]["table1.CGF60.SMC.joint1"] = 0.073
    text = sensitivity.readings_markdown(paper.Profile(name="p"), results, expected)
    assert "| 1 | `rho_both` | ×1 | ×1 | ×1 | — |" in text
    assert "| table1.CGF60.SMC.joint1 | 0.073 | 0.146 | 0.146 | 0.073 |" in text
    assert "`paper_text` | ×1.414 | ×2 | ×1 | `rho_model`" in text


def test_generated_sections_replace_only_between_markers(tmp_path):
    doc = tmp_path / "doc.md"
    start, end = paper_report._generated_markers("x")
    doc.write_text(f"before\n{start}\nold\n{end}\nafter\n")
    assert paper.write_generated_section("x", "new table\n", doc) == doc
    assert doc.read_text() == f"before\n{start}\nnew table\n{end}\nafter\n"
    assert paper.write_generated_section("y", "other", doc) is None
    assert "other" not in doc.read_text()


def test_a_profile_file_names_its_bad_reading_with_file_key_and_line(tmp_path):
    (tmp_path / "template.yaml").write_text("name: template\nreading:\n  rho_on: mod\n")
    with pytest.raises(UserError) as info:
        paper.load_profile("template", directory=tmp_path)
    text = str(info.value)
    assert "template.yaml:3: reading.rho_on:" in text and "\n" not in text


def test_calibrated_profiles_carry_their_reading():
    from fsmc_mj.paper import calibrate

    values = {p.key: p.low for p in calibrate.SEARCH_SPACE}
    assert calibrate.profile_from(values).reading == paper.Reading()
    fitted = calibrate.profile_from(values, reading=paper.READINGS["rho_model"])
    assert fitted.reading.rho_on == "model"
    overrides = paper.cell_overrides(paper.Cell("table1", "CGF20", "fsmc"), fitted)
    assert overrides[-2:] == ["faults.0.rho_on=model", "faults.1.rho_on=model"]


def test_compare_readings_command_ranks_and_writes(tmp_path, capsys, monkeypatch):
    from fsmc_mj.cli import main

    monkeypatch.setattr(paper, "READINGS", {k: paper.READINGS[k]
                                            for k in ("paper_text", "cgf_remaining")})
    monkeypatch.setattr(sensitivity, "_cells", lambda: [paper.Cell("table1", "CGF60", "fsmc")])
    written = {}
    monkeypatch.setattr(paper.report, "write_generated_section",
                        lambda name, text, doc=None: written.setdefault(name, text) and None)
    with pytest.raises(SystemExit) as info:
        main(["paper", "--compare-readings", "--workers", "1", "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    assert info.value.code == 0, err
    text = (tmp_path / "readings-literal.md").read_text()
    assert written["readings-literal"] == text
    assert "| table1.CGF60.FSMC.joint1 | 0.007 |" in text
    # Literal FSMC at CGF 60 %: 0.339 rad under the loss reading, closer under ρ = CGF.
    assert "closest reading for profile literal: cgf_remaining" in out
