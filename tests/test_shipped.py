"""Shipped files by name, from anywhere, in the source tree and in an installed package."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from fsmc_mj import UserError, load_scenario, paper
from fsmc_mj.core import shipped
from fsmc_mj.paper import calibrate
from fsmc_mj.paper import report as paper_report
from fsmc_mj.sweep import load_sweep
from tests.conftest import ROOT, SCENARIOS
from tests.test_cli import SHORT, _cli

#: Where the names lead: the repository's scenarios/ in a source checkout (an editable
#: install), their copies inside the package when it is installed (as CI installs it).
SHIPPED_SCENARIOS = shipped.path("scenarios")


def test_shipped_scenarios_and_sweeps_load_by_name_from_anywhere(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    scenario = load_scenario("paper/cgf_40", ["controller.kind=smc"])
    assert scenario.source_path == SHIPPED_SCENARIOS / "paper" / "cgf_40.yaml"
    assert scenario.name == "cgf_40" and scenario.controller.kind == "smc"
    assert load_scenario("examples/payload_mismatch.yaml").plant.payload_mass == 5.0
    sweep = load_sweep("sweeps/cgf_fsmc_alpha")
    assert sweep.base == SHIPPED_SCENARIOS / "paper" / "cgf_40.yaml" and len(sweep.points) == 30
    # A sweep of one's own may name a shipped scenario as its base.
    (tmp_path / "mine.yaml").write_text(
        "base: paper/cgf_60\naxes: [{key: controller.alpha, values: [0.3, 0.7]}]\n")
    assert load_sweep("mine.yaml").base == SHIPPED_SCENARIOS / "paper" / "cgf_60.yaml"


def test_a_path_that_exists_wins_over_a_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper").mkdir()
    (tmp_path / "paper" / "cgf_40").write_text("name: mine\nduration: 1.0\n")
    assert load_scenario("paper/cgf_40").name == "mine"


@pytest.mark.parametrize(("load", "kind"), [(load_scenario, "scenario"),
                                            (load_sweep, "sweep")])
def test_an_unknown_name_is_one_line(tmp_path, monkeypatch, load, kind):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(UserError) as info:
        load("paper/cgf_41")
    assert str(info.value) == (f"paper/cgf_41: no such file, nor a shipped {kind} of that "
                               "name (`fsmc-mj list` shows them)")
    # Names are per kind: a sweep is not a scenario.
    with pytest.raises(UserError, match="no such file"):
        load("sweeps/cgf_fsmc_alpha" if kind == "scenario" else "paper/cgf_40")


def test_run_and_sweep_by_name_on_the_command_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code, out, err = _cli(capsys, "run", "paper/cgf_40", "--out", str(tmp_path), "--json",
                          *SHORT)
    assert code == 0, err
    assert json.loads(out)[0]["scenario"] == "cgf_40"
    code, _, err = _cli(capsys, "validate", "paper/cgf_40", "examples/damping_friction")
    assert code == 0, err


def test_list_names_every_shipped_file_with_its_description(capsys):
    listed = {(e.kind, e.name): e for e in shipped.entries()}
    # Every YAML file under scenarios/ is a named scenario, sweep or profile, except the
    # paper's values for --check.
    files = {p.relative_to(SCENARIOS) for p in SCENARIOS.rglob("*.yaml")} - {
        Path("paper/check/expected.yaml")}
    assert {e.path.relative_to(SHIPPED_SCENARIOS) for e in listed.values()} == files
    assert ("scenario", "paper/cgf_40") in listed and ("sweep", "sweeps/payload_random") in listed
    assert {name for kind, name in listed if kind == "profile"} == {"calibrated", "template"}
    code, out, _ = _cli(capsys, "list")
    text = " ".join(out.split())
    assert code == 0
    for entry in listed.values():
        assert entry.description and "\n" not in entry.description
        assert f"{entry.kind} │ {entry.name} │" in text
    assert "profile │ literal │ every value the paper states" in text


def test_paper_runs_a_profile_file(tmp_path):
    values = {p.key: p.low for p in calibrate.SEARCH_SPACE}
    profile = calibrate.profile_from(values, {"fit_objective": 0.5})
    path = calibrate.write_profile(profile, tmp_path / "fitted.yaml")
    assert paper.load_profile(str(path)) == profile
    assert paper.load_profile("calibrated").overrides != profile.overrides  # the shipped one


def test_a_bad_override_is_blamed_on_the_profile_files_line(tmp_path, capsys):
    bad = tmp_path / "mine.yaml"
    bad.write_text("name: mine\noverrides:\n  all:\n    duration: 5.0\n"
                   "  fsmc:\n    controller.alpha: 1.5\n")
    code, _, err = _cli(capsys, "paper", "--profile", str(bad), "--out", str(tmp_path))
    assert code == 2
    assert err == (f"fsmc-mj: error: {bad}:6: overrides.fsmc.controller.alpha: must be in "
                   "(0, 1), got 1.5\n")
    bad.write_text("name: mine\noverrides:\n  smc:\n    controller.lamda: 3\n")
    code, _, err = _cli(capsys, "paper", "--profile", str(bad), "--out", str(tmp_path))
    assert code == 2 and f"{bad}:4: overrides.smc.controller.lamda: unknown key" in err
    # Wrong only together with the scenario's values: still the profile's line.
    bad.write_text("name: mine\noverrides:\n  all:\n    duration: 1.0\n")
    code, _, err = _cli(capsys, "paper", "--profile", str(bad), "--out", str(tmp_path))
    assert code == 2 and err.startswith(
        f"fsmc-mj: error: {bad}:4: overrides.all.duration: metrics: steady_state_from "), err
    assert list(tmp_path.iterdir()) == [bad]


def _fast_fit(**_kwargs) -> paper.Profile:
    """`calibrate.calibrate` without the fit: where the CLI writes is under test."""
    return calibrate.profile_from({p.key: p.low for p in calibrate.SEARCH_SPACE},
                                  {"fit_objective": 1.0, "held_out_objective": 2.0,
                                   "best_values": {}})


def test_calibrate_writes_under_logs_never_into_the_package(tmp_path, monkeypatch, capsys):
    shipped_profile = SCENARIOS / "paper" / "profiles" / "calibrated.yaml"
    before = shipped_profile.read_bytes()
    monkeypatch.setattr(calibrate, "calibrate", _fast_fit)
    monkeypatch.chdir(tmp_path)
    code, out, err = _cli(capsys, "calibrate", "--trials", "1")
    assert code == 0, err
    written = tmp_path / "logs" / "calibrated.yaml"
    assert f"written: {Path('logs') / 'calibrated.yaml'}" in out
    assert paper.load_profile(str(written)) == _fast_fit()
    assert shipped_profile.read_bytes() == before
    code, _, err = _cli(capsys, "calibrate", "--out", str(tmp_path))  # a folder
    assert code == 0, err
    assert paper.load_profile(str(tmp_path / "calibrated.yaml")) == _fast_fit()
    inside = Path(calibrate.__file__).parent / "calibrated.yaml"
    code, _, err = _cli(capsys, "calibrate", "--out", str(inside))
    assert code == 2 and f"{inside}: will not write into the installed package" in err
    assert not inside.exists()


def _install_copy(site: Path) -> Path:
    """The package laid out as its wheel installs it: the wheel's packages plus
    pyproject.toml's force-include, nothing else."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    wheel = config["tool"]["hatch"]["build"]["targets"]["wheel"]
    for package in wheel["packages"]:
        shutil.copytree(ROOT / package, site / Path(package).name,
                        ignore=shutil.ignore_patterns("__pycache__"))
    for source, target in wheel["force-include"].items():
        shutil.copytree(ROOT / source, site / target)
    return site / "fsmc_mj"


INSTALLED = """
import json, sys
from pathlib import Path
import fsmc_mj
from fsmc_mj.paper import calibrate
from fsmc_mj.paper import report as paper_report
from fsmc_mj import cli, paper
from fsmc_mj.core import shipped
from fsmc_mj.core.arm import default_model_path

def code(*argv):
    try:
        cli.main(list(argv))
    except SystemExit as exc:
        return exc.code

calibrate.calibrate = lambda **kw: calibrate.profile_from(
    {p.key: p.low for p in calibrate.SEARCH_SPACE},
    {"fit_objective": 1.0, "held_out_objective": 2.0, "best_values": {}})
shipped_profile = shipped.path("scenarios", "paper", "profiles", "calibrated.yaml")
before = shipped_profile.read_bytes()
facts = {
    "package": str(Path(fsmc_mj.__file__).parent), "root": str(shipped.root()),
    "model": str(default_model_path()), "paper_dir": str(paper.paper_dir()),
    "tolerance": paper.load_expected().tolerance,
    "profiles": paper.profile_names(),
    "calibrated": paper.load_profile("calibrated").name,
    "run": code("run", "paper/cgf_40", "--set", "duration=0.3",
                "--set", "metrics.steady_state_from=0.1", "--out", "."),
    "sweep": len(__import__("fsmc_mj.sweep").sweep.load_sweep("sweeps/cgf_fsmc_alpha").points),
    "list": code("list"),
    "calibrate": code("calibrate", "--trials", "1"),
    "calibrate_into_package": code("calibrate", "--out", str(shipped_profile)),
    "paper_profile_file": paper.load_profile("logs/calibrated.yaml").name,
}
facts["package_unchanged"] = shipped_profile.read_bytes() == before
print("FACTS " + json.dumps(facts))
"""


def test_an_installed_package_finds_its_shipped_files_by_name(tmp_path):
    package = _install_copy(tmp_path / "site")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "site")}
    done = subprocess.run([sys.executable, "-c", INSTALLED], cwd=elsewhere, env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    facts = json.loads(done.stdout.split("FACTS ", 1)[1])
    assert facts["package"] == facts["root"] == str(package)
    assert facts["model"] == str(package / "models" / "two_link.xml")
    assert facts["paper_dir"] == str(package / "scenarios" / "paper")
    assert facts["tolerance"] == paper.load_expected().tolerance
    assert facts["profiles"] == ["literal", "calibrated", "template"]
    assert facts["calibrated"] == "calibrated" and facts["sweep"] == 30
    assert (facts["run"], facts["list"], facts["calibrate"]) == (0, 0, 0)
    assert "paper/hw_offset_300" in done.stdout and "sweeps/cgf_fsmc_alpha" in done.stdout
    assert facts["calibrate_into_package"] == 2 and facts["package_unchanged"]
    assert "will not write into the installed package" in done.stderr
    assert facts["paper_profile_file"] == "calibrated"
    assert len(list(elsewhere.glob("cgf_40-*.mcap"))) == 1
    assert (elsewhere / "logs" / "calibrated.yaml").is_file()


def test_a_name_too_long_for_the_os_is_one_line():
    with pytest.raises(UserError, match="cannot read"):
        load_scenario("a" * 5000)
    with pytest.raises(UserError, match="unknown profile"):
        paper.load_profile("a" * 5000)


def test_a_profile_name_follows_the_scenario_name_rule(tmp_path):
    for bad in ("../../escape", '""', "a/b"):
        path = tmp_path / "p.yaml"
        path.write_text(f"name: {bad}\n")
        with pytest.raises(UserError, match=r"p\.yaml:1: name: (must be letters, digits|"
                                            r"must have at least 1 character)"):
            paper.load_profile(str(path))
    unnamed = tmp_path / "my fit é.yaml"
    unnamed.write_text("description: no name\n")
    assert paper.load_profile(str(unnamed)).name == "my_fit_e"


def test_only_a_shipped_profile_loaded_by_name_writes_doc_sections(tmp_path):
    start, end = paper_report._generated_markers("readings-calibrated")
    doc = tmp_path / "reproduction.md"
    doc.write_text(f"{start}\nold\n{end}\n")
    mine = tmp_path / "calibrated.yaml"  # a user's file named like the shipped profile
    mine.write_text("name: calibrated\n")
    for profile in (paper.load_profile(str(mine)), paper.load_profile("calibrated", tmp_path)):
        assert paper.write_profile_section(profile, "readings-calibrated", "new", doc) is None
        assert "old" in doc.read_text()
    read = paper.load_profile("calibrated").model_copy(
        update={"reading": paper.READINGS["rho_model"]})
    assert paper.write_profile_section(read, "readings-calibrated", "new", doc) == doc
    assert doc.read_text() == f"{start}\nnew\n{end}\n"
    assert paper.write_profile_section(paper.load_profile("literal"), "x", "y", doc) is None


@pytest.mark.parametrize(("out", "written"), [
    ("new/deep/dir/", "new/deep/dir/calibrated.yaml"),
    ("study", "study/calibrated.yaml"),
    ("existing.yaml", "existing.yaml/calibrated.yaml"),  # a folder, though named .yaml
    ("fit.yml", "fit.yml"),
    ("sub/fit.yaml", "sub/fit.yaml"),
])
def test_calibrate_out_is_a_folder_unless_named_yaml(tmp_path, monkeypatch, capsys, out,
                                                     written):
    monkeypatch.setattr(calibrate, "calibrate", _fast_fit)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "existing.yaml").mkdir()
    code, _, err = _cli(capsys, "calibrate", "--out", out)
    assert code == 0, err
    assert paper.load_profile(str(tmp_path / written)) == _fast_fit()


def test_a_profile_file_is_checked_like_a_scenario_file(tmp_path):
    """Profiles go through the scenario files' toolkit: located, worded, with suggestions."""
    path = tmp_path / "p.yaml"
    path.write_text("name: mine\noverides: {}\n")
    with pytest.raises(UserError) as info:
        paper.load_profile(str(path))
    assert str(info.value) == f"{path}:2: overides: unknown key (did you mean 'overrides'?)"
    path.write_text("name: mine\nreading: {rho_on: modle}\n")
    with pytest.raises(UserError) as info:
        paper.load_profile(str(path))
    assert str(info.value) == (f"{path}:2: reading.rho_on: must be 'applied', 'model' or "
                               "'both', got 'modle'")
