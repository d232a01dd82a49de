"""Scenario validation: every bad input is one clear line naming file, key and line."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from fsmc_mj import UserError, build_model, load_scenario
from tests.conftest import SCENARIOS

GOOD = """\
name: good
duration: 1.0
timestep: 0.001
controller:
  kind: fsmc
  alpha: 0.5
faults:
  - {joint: joint1, kind: gain, value: 0.4}
"""

# (description, file text, expected fragment of the one-line message)
BAD = [
    ("bad condition", GOOD.replace("value: 0.4}", "value: 0.4, when: 'abs(q3) > 1'}"),
     "bad.yaml:8: faults.0.when: condition 'abs(q3) > 1': unknown name 'q3'"),
    ("negative noise std", GOOD + "disturbance: {kind: noise, std: -1.0}\n",
     "bad.yaml:9: disturbance.std: must be >= 0 for each joint"),
    ("impulse without time", GOOD + "disturbance: {kind: impulse, value: 5.0}\n",
     "bad.yaml:9: disturbance.at: missing required key"),
    ("malformed YAML", "name: x\nduration: [1.0\n", "bad.yaml:3: invalid YAML"),
    (
        "unknown key",
        GOOD + "durration: 2\n",
        "bad.yaml:9: durration: unknown key (did you mean 'duration'?)",
    ),
    (
        "unknown nested key",
        GOOD.replace("alpha: 0.5", "alhpa: 0.5"),
        "bad.yaml:6: controller.alhpa: unknown key (did you mean 'alpha'?)",
    ),
    (
        "alpha out of range",
        GOOD.replace("alpha: 0.5", "alpha: 1.5"),
        "bad.yaml:6: controller.alpha: must be in (0, 1), got 1.5",
    ),
    (
        "wrong type",
        GOOD.replace("duration: 1.0", "duration: fast"),
        "bad.yaml:2: duration: must be a valid number",
    ),
    (
        "NaN",
        GOOD.replace("duration: 1.0", "duration: .nan"),
        "bad.yaml:2: duration: must be finite",
    ),
    (
        "inf",
        GOOD.replace("alpha: 0.5", "alpha: .inf"),
        "bad.yaml:6: controller.alpha: must be finite",
    ),
    (
        "non-positive duration",
        GOOD.replace("duration: 1.0", "duration: 0"),
        "bad.yaml:2: duration: must be greater than 0",
    ),
    (
        "non-positive step",
        GOOD.replace("timestep: 0.001", "timestep: -0.001"),
        "bad.yaml:3: timestep: must be greater than 0",
    ),
    (
        "period not a multiple",
        GOOD + "control_period: 0.0015\n",
        "bad.yaml:9: control_period: must be a whole multiple of timestep (0.001), got 0.0015",
    ),
    (
        "unknown joint",
        GOOD.replace("joint: joint1", "joint: joint3"),
        "bad.yaml:8: faults.0.joint: must be one of the plant's joints (joint1, joint2), "
        "got 'joint3'",
    ),
    (
        "unknown fault kind",
        GOOD.replace("kind: gain", "kind: stuckk"),
        "bad.yaml:8: faults.0.kind: unknown kind 'stuckk'",
    ),
    (
        "unknown controller kind",
        GOOD.replace("kind: fsmc", "kind: lqr"),
        "bad.yaml:5: controller.kind: unknown kind 'lqr'",
    ),
    ("missing required key", "name: x\n", "bad.yaml: duration: missing required key"),
    (
        "fault window backwards",
        GOOD.replace("value: 0.4}", "value: 0.4, start: 2, end: 1}"),
        "bad.yaml:8: faults.0: end must be after start",
    ),
    (
        "bool in number",
        GOOD.replace("alpha: 0.5", "alpha: true"),
        "controller.alpha: must be a number",
    ),
    (
        "string in number",
        GOOD.replace("alpha: 0.5", "alpha: '0.5'"),
        "controller.alpha: must be a valid number",
    ),
    ("duplicate key", GOOD + "duration: 3\n", "bad.yaml:9: duration: duplicate key"),
    (
        "per-joint list of 3",
        GOOD.replace("alpha: 0.5", "C: [1, 2, 3]"),
        "bad.yaml:6: controller.C: 3 values given, the plant has 2 joints (joint1, joint2)",
    ),
    ("not a mapping", "- 1\n- 2\n", "bad.yaml: a scenario must be a mapping"),
    ("empty file", "", "bad.yaml: empty scenario file"),
    (
        "python tag",
        GOOD + "x: !!python/object/apply:os.system ['true']\n",
        "bad.yaml:9: invalid YAML",
    ),
    (
        "missing MJCF",
        GOOD + "plant: {model: nowhere.xml}\n",
        "bad.yaml:9: plant.model: no such MJCF file",
    ),
    (
        "steady window after end",
        GOOD + "metrics: {steady_state_from: 5.0}\n",
        "bad.yaml:9: metrics: steady_state_from (5.0) must be before the end of the run (1.0)",
    ),
    *(
        (what, GOOD.replace("kind: gain, value: 0.4", fault), expected)
        for what, fault, expected in [
            ("negative noise std", "kind: noise, std: -1",
             "bad.yaml:8: faults.0.std: must be greater than or equal to 0"),
            ("duty above 1", "kind: intermittent, period: 1, duty: 1.5, fault: {kind: float}",
             "bad.yaml:8: faults.0.duty: must be in (0, 1], got 1.5"),
            ("duty 0", "kind: intermittent, period: 1, duty: 0, fault: {kind: float}",
             "bad.yaml:8: faults.0.duty: must be in (0, 1], got 0"),
            ("stuck value not a number", "kind: stuck, value: high",
             "bad.yaml:8: faults.0.value: must be a valid number"),
            ("saturation limit not positive", "kind: saturation, limit: 0",
             "bad.yaml:8: faults.0.limit: must be greater than 0"),
            ("negative delay", "kind: delay, value: -0.01",
             "bad.yaml:8: faults.0.value: must be greater than 0"),
            ("drift without rate", "kind: drift",
             "bad.yaml:8: faults.0.rate: missing required key"),
            ("intermittent without schedule", "kind: intermittent, fault: {kind: float}",
             "bad.yaml:8: faults.0: needs period and duty, or windows"),
            ("intermittent window backwards",
             "kind: intermittent, windows: [[2, 1]], fault: {kind: float}",
             "bad.yaml:8: faults.0.windows: each window must be [t0, t1] with 0 <= t0 < t1"),
            ("unknown wrapped kind", "kind: intermittent, windows: [[0, 1]], fault: {kind: jam}",
             "bad.yaml:8: faults.0.fault.kind: unknown kind 'jam'"),
            ("friction without friction", "kind: friction",
             "bad.yaml:8: faults.0: needs damping or frictionloss > 0"),
            ("negative friction damping", "kind: friction, damping: -0.5",
             "bad.yaml:8: faults.0.damping: must be greater than or equal to 0"),
            ("negative friction loss", "kind: friction, frictionloss: -1",
             "bad.yaml:8: faults.0.frictionloss: must be greater than or equal to 0"),
            ("lock with a value", "kind: lock, value: 0.5",
             "bad.yaml:8: faults.0.value: unknown key"),
            ("lock on a sensor", "kind: lock, sensor: position",
             "bad.yaml:8: faults.0.kind: unknown kind 'lock'"),
            ("wrapped fault on the other joint",
             "kind: intermittent, windows: [[0, 1]], fault: {kind: float, joint: joint2}",
             "bad.yaml:8: faults.0.fault.joint: must be the wrapper's joint (joint1)"),
        ]
    ),
]


@pytest.mark.parametrize(("what", "text", "expected"), BAD, ids=[b[0] for b in BAD])
def test_bad_scenario_message(tmp_path, what, text, expected):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(UserError) as info:
        load_scenario(path)
    message = str(info.value)
    assert "\n" not in message
    assert expected.replace("bad.yaml", str(path)) in message, message


def test_non_utf8_file(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_bytes(b"name: \xff\xfe\n")
    with pytest.raises(UserError, match="not UTF-8"):
        load_scenario(path)


def test_missing_file(tmp_path):
    with pytest.raises(UserError, match="no such file"):
        load_scenario(tmp_path / "absent.yaml")


def test_good_scenario_fills_defaults(tmp_path):
    path = tmp_path / "good.yaml"
    path.write_text(GOOD)
    sc = load_scenario(path)
    assert sc.controller.C == (20.0, 20.0) and sc.controller.K == (5.0, 5.0)
    assert sc.period == 0.001 and sc.substeps == 1 and sc.n_samples == 1000
    assert sc.source_text == GOOD
    resolved = sc.resolved()
    assert resolved["controller"]["fractional"]["method"] == "soe"
    assert resolved["faults"][0]["end"] is None
    # The resolved form is itself a valid scenario that resolves to the same thing.
    assert load_scenario(resolved).resolved() == resolved


def test_overrides(tmp_path):
    path = tmp_path / "good.yaml"
    path.write_text(GOOD)
    sc = load_scenario(path, ["controller.alpha=0.7", "faults.0.value=0.25", "seed=3"])
    assert sc.controller.alpha == 0.7 and sc.faults[0].value == 0.25 and sc.seed == 3
    sc = load_scenario(path, ["controller={kind: smc}", "controller.k=30"])
    assert sc.controller.kind == "smc" and sc.controller.k == (30.0, 30.0)
    with pytest.raises(UserError, match="expected KEY=VALUE"):
        load_scenario(path, ["controller.alpha"])
    with pytest.raises(UserError) as err:
        load_scenario(path, ["controller.alpha=1.5"])
    assert str(err.value) == "--set controller.alpha=1.5: must be in (0, 1), got 1.5"
    with pytest.raises(UserError, match=r"faults\.5\.value"):
        load_scenario(path, ["faults.5.value=1"])
    with pytest.raises(UserError, match=r"cannot set faults\.²"):  # a digit, not an index
        load_scenario(path, ["faults.²=1"])


def test_a_bad_override_is_blamed_on_its_argument_not_on_a_line_of_the_file(tmp_path):
    path = tmp_path / "good.yaml"
    path.write_text(GOOD)
    cases = {
        "controller.alpha=7": "--set controller.alpha=7: must be in (0, 1), got 7.0",
        "faults.0.value=abc": "--set faults.0.value=abc: must be a valid number, got 'abc'",
        "controller={kind: pd, kp: x}": "--set controller={kind: pd, kp: x}: must be a number "
                                        "or a list of 2 numbers (one per joint: joint1, "
                                        "joint2), got 'x'",
    }
    for override, message in cases.items():
        with pytest.raises(UserError) as err:
            load_scenario(path, [override])
        assert str(err.value) == message and err.value.key is not None
    # A mistake in the file stays on its line, whatever else is overridden.
    path.write_text(GOOD.replace("alpha: 0.5", "alpha: 5.0"))
    with pytest.raises(UserError) as err:
        load_scenario(path, ["seed=3"])
    assert str(err.value).startswith(f"{path}:") and "controller.alpha" in str(err.value)


def test_overrides_wrong_only_with_the_file_s_values_are_blamed_on_the_overrides(tmp_path):
    path = tmp_path / "good.yaml"
    path.write_text(GOOD + "metrics: {steady_state_from: 0.5}\n")
    with pytest.raises(UserError) as err:
        load_scenario(path, ["duration=0.2", "seed=1"])
    assert str(err.value) == (
        "--set duration=0.2, --set seed=1: metrics: steady_state_from (0.5) must be before "
        f"the end of the run (0.2) ({path}:9)")
    # A file that is wrong by itself keeps the blame.
    path.write_text(GOOD + "metrics: {steady_state_from: 5.0}\n")
    with pytest.raises(UserError) as err:
        load_scenario(path, ["seed=1"])
    assert str(err.value).startswith(f"{path}:9: metrics: steady_state_from (5.0)")


def test_an_mjcf_path_given_by_an_override_is_relative_to_the_working_directory(
        tmp_path, monkeypatch):
    from tests.conftest import MODEL_PATH

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "arm.xml").write_text(MODEL_PATH.read_text())
    path = tmp_path / "good.yaml"
    path.write_text(GOOD)
    monkeypatch.chdir(elsewhere)
    assert load_scenario(path, ["plant.model=arm.xml"]).plant_path == elsewhere / "arm.xml"
    assert load_scenario(path, ["plant={model: arm.xml}"]).plant_path == elsewhere / "arm.xml"
    path.write_text(GOOD + "plant: {model: arm.xml}\n")  # in the file: beside the file
    with pytest.raises(UserError, match="no such MJCF file"):
        load_scenario(path)


def test_an_override_that_creates_a_section_is_blamed_for_it(tmp_path):
    path = tmp_path / "bare.yaml"
    path.write_text("duration: 1.0\n")
    with pytest.raises(UserError) as err:
        load_scenario(path, ["faults.0.kind=gain"])
    assert str(err.value).startswith("--set faults.0.kind=gain: ")


def test_a_key_of_another_kind_names_that_kind(tmp_path):
    path = tmp_path / "good.yaml"
    path.write_text(GOOD)  # controller.kind: fsmc
    with pytest.raises(UserError) as err:
        load_scenario(path, ["controller.k=30"])
    assert str(err.value) == ("--set controller.k=30: unknown key: 'k' is a key of kind "
                              "'smc', and controller.kind is 'fsmc'")
    with pytest.raises(UserError) as err:
        load_scenario(path, ["controller={kind: pd}", "controller.K=3"])
    assert ("'K' is a key of kind 'fsmc' or 'template_fsmc' or 'ndob_smc', and "
            "controller.kind is 'pd'") in str(err.value)
    # A typo is matched against the keys of its own section only.
    with pytest.raises(UserError) as err:
        load_scenario(path, ["controller.fractional.methd=soe"])
    assert str(err.value).endswith("unknown key (did you mean 'method'?)")
    with pytest.raises(UserError) as err:
        load_scenario(path, ["faults.0.valeu=1"])
    assert str(err.value).endswith("unknown key (did you mean 'value'?)")


def test_a_scenario_without_a_name_is_named_after_its_file(tmp_path):
    path = tmp_path / "my run é.yaml"
    path.write_text(GOOD.replace("name: good\n", ""))
    assert "name:" not in path.read_text()
    assert load_scenario(path).name == "my_run_e"
    symbols = tmp_path / "€€.yaml"
    symbols.write_text(path.read_text())
    assert load_scenario(symbols).name == "scenario"


def test_exponent_numbers_without_a_dot_are_floats(tmp_path):
    # YAML 1.1 (PyYAML's default) reads `1e-3` as a string; a scenario must not.
    path = tmp_path / "good.yaml"
    path.write_text(GOOD.replace("timestep: 0.001", "timestep: 1e-3"))
    assert "timestep: 1e-3" in path.read_text()
    sc = load_scenario(path, ["duration=2E0", "controller.alpha=5e-1"])
    assert sc.timestep == 0.001 and sc.duration == 2.0 and sc.controller.alpha == 0.5
    with pytest.raises(UserError, match="duration=1e: must be a valid number, got '1e'"):
        load_scenario(path, ["duration=1e"])


def test_only_true_and_false_are_booleans(tmp_path):
    # YAML 1.1 (PyYAML's default) reads `off` and `yes` as booleans; a scenario must not.
    from fsmc_mj.core.yamlfiles import load_yaml

    assert load_yaml("[true, True, TRUE, false, False, FALSE]") == [True] * 3 + [False] * 3
    assert load_yaml("[off, on, yes, no, y, n]") == ["off", "on", "yes", "no", "y", "n"]
    path = tmp_path / "good.yaml"
    path.write_text(GOOD + "plant: {gravity: off}\n")
    assert load_scenario(path).plant.gravity == "off"
    with pytest.raises(UserError, match="must be a valid boolean, got 'yes'"):
        load_scenario(path, ["faults=[{joint: joint1, kind: float, latch: yes}]"])


def test_paper_scenarios_validate_under_every_controller():
    paths = sorted(p for pattern in ("cgf_*", "cdf_*", "hw_*")
                   for p in (SCENARIOS / "paper").glob(f"{pattern}.yaml"))
    assert len(paths) == 9
    for path in paths:
        for kind in ("smc", "fsmc", "pd"):
            sc = load_scenario(path, [f"controller.kind={kind}"])
            assert sc.controller.kind == kind and sc.name == path.stem


@pytest.mark.parametrize(("what", "text", "expected"), BAD[:4], ids=[b[0] for b in BAD[:4]])
def test_cli_bad_input_exit_2_one_line_nothing_written(tmp_path, what, text, expected):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    out = tmp_path / "logs"
    out.mkdir()
    proc = subprocess.run(
        [sys.executable, "-m", "fsmc_mj.cli", "run", str(path), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert expected.replace("bad.yaml", str(path)) in lines[0]
    assert list(out.iterdir()) == []


def test_cli_one_bad_file_among_good_writes_nothing(tmp_path):
    good, bad = tmp_path / "good.yaml", tmp_path / "bad.yaml"
    good.write_text(GOOD)
    bad.write_text(GOOD.replace("alpha: 0.5", "alpha: 2"))
    out = tmp_path / "logs"
    out.mkdir()
    proc = subprocess.run(
        [sys.executable, "-m", "fsmc_mj.cli", "run", str(good), str(bad), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2 and list(out.iterdir()) == []


def test_relative_plant_path_resolves_against_scenario_file(tmp_path):
    from fsmc_mj.core.arm import default_model_path

    (tmp_path / "arm.xml").write_text(Path(default_model_path()).read_text())
    sub = tmp_path / "sub"
    sub.mkdir()
    path = sub / "s.yaml"
    path.write_text(GOOD + "plant: {model: ../arm.xml}\n")
    assert load_scenario(path).plant_path == (tmp_path / "arm.xml").resolve()


def test_every_scenario_key_is_documented():
    from fsmc_mj.core.scenario import KNOWN_KEYS

    doc = (SCENARIOS.parent / "docs" / "scenarios.md").read_text()
    missing = sorted(k for k in KNOWN_KEYS if not re.search(rf"[`.]{re.escape(k)}[`.]", doc))
    assert missing == []


def test_a_sweep_or_profile_file_given_as_a_scenario_says_what_it_is():
    sweep = SCENARIOS / "sweeps" / "cgf_fsmc_alpha.yaml"
    profile = SCENARIOS / "paper" / "profiles" / "template.yaml"
    with pytest.raises(UserError) as err:
        load_scenario(sweep, ["duration=1.0"])
    assert str(err.value) == (f"{sweep}: not a scenario but a sweep file: run it with "
                              "`fsmc-mj sweep`")
    with pytest.raises(UserError, match="not a scenario but a paper profile"):
        load_scenario(profile)


def test_a_name_that_cannot_name_a_file_says_which_characters_it_may_have():
    with pytest.raises(UserError) as err:
        load_scenario(SCENARIOS / "paper" / "cgf_40.yaml", ["name=my run é"])
    assert str(err.value) == ("--set name=my run é: must be letters, digits, '_', '.' and '-' "
                              "only (it names files), got 'my run é'")


def test_every_value_the_schema_accepts_is_one_the_implementation_knows():
    # Integrators, fractional methods and derivative forms are each listed once; the
    # schema's choices are exactly what the plant and the operators take.
    from typing import get_args

    from fsmc_mj.core import fractional, scenario
    from fsmc_mj.core.controllers import FSMC
    from fsmc_mj.core.plant import INTEGRATORS

    fields = scenario.FractionalConfig.model_fields
    assert get_args(scenario.ScenarioSpec.model_fields["integrator"].annotation) == tuple(
        INTEGRATORS)
    assert get_args(fields["method"].annotation) == fractional.METHODS
    assert get_args(fields["derivative"].annotation) == fractional.DERIVATIVES
    for method in fractional.METHODS:
        fractional.Caputo(0.5, 1e-3, method=method)
    for derivative in fractional.DERIVATIVES:
        FSMC(1e-3, derivative=derivative)
    for name in INTEGRATORS:
        assert build_model(load_scenario({"name": "x", "duration": 0.01,
                                          "integrator": name})).opt.integrator == INTEGRATORS[name]


def test_overrides_given_as_one_string_are_one_line():
    with pytest.raises(UserError, match=r"^overrides: a list of KEY=VALUE strings, got the "
                                        r"string 'duration=1.0'$"):
        load_scenario("paper/cgf_60", "duration=1.0")
