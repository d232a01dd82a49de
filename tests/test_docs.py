"""The README's commands are the ones CI runs; the docs name what exists."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from tests.conftest import ROOT


def _readme_commands() -> list[str]:
    return re.findall(r"```bash\n(python3 -m venv[^\n]+)\n```", (ROOT / "README.md").read_text())


def test_ci_runs_the_readme_test_command():
    main_job, tests = _readme_commands()
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1]
    assert ci == tests
    assert "fsmc-mj paper" in main_job and "pytest" in tests


def test_readme_cli_commands_exist():
    from fsmc_mj.cli import app

    names = {c.name or c.callback.__name__.replace("_", "-") for c in app.registered_commands}
    used = set(re.findall(r"^fsmc-mj ([a-z-]+)", (ROOT / "README.md").read_text(), re.M))
    assert used and used <= names, used - names


def _shipped_text_files():
    """The files a user gets: the package, the docs, the README, scenarios, benchmarks."""
    for folder in ("src", "docs", "scenarios", "benchmarks", "examples"):
        yield from (p for p in (ROOT / folder).rglob("*")
                    if p.suffix in {".py", ".md", ".yaml", ".xml"} and p.is_file())
    yield ROOT / "README.md"


def test_the_project_stands_alone():
    """Nothing points outside the repository or speaks of how the project is worked on."""
    outside = re.compile(r"\.\./shared|shared/notes|shared/paper|shared/tools")
    process = re.compile(r"\b(?:session \d|the issue\b|issue[- ]\d|issues ask)", re.I)
    found = [f"{p.relative_to(ROOT)}:{n}: {line.strip()}"
             for p in _shipped_text_files()
             for n, line in enumerate(p.read_text().splitlines(), 1)
             if outside.search(line) or process.search(line)]
    assert not found, "\n".join(found)


#: README ``fsmc-mj`` lines `test_readme_commands_run_on_a_fresh_clone` does not run, and
#: why: a placeholder, or a run time of more than 30 s (measured on 2 cores).
NOT_RUN = {
    "fsmc-mj paper --study sensitivity": "about 80 s: the suite once per reading flipped",
    "fsmc-mj paper --profile template --compare-readings":
        "about 30 s (14 cells under each of 7 readings), and it rewrites a generated "
        "section of docs/reproduction.md",
    "fsmc-mj calibrate --trials 200": "about 8 min: 200 trials",
    "fsmc-mj paper --profile logs/calibrated.yaml": "reads what the calibrate line writes",
    "RAY_ADDRESS=head:6379 fsmc-mj sweep SWEEP.yaml --executor ray":
        "placeholders: a cluster address and SWEEP.yaml",
    "fsmc-mj replay logs/NAME.mcap --save NAME.rrd": "placeholder NAME",
    "fsmc-mj info logs/NAME.mcap": "placeholder NAME",
    "fsmc-mj replay logs/NAME.mcap --ros2 NAME.ros2.mcap": "placeholder NAME",
    "fsmc-mj recover logs/NAME.mcap.part": "placeholder NAME",
    "fsmc-mj bench": "about 10 min: every benchmark at full size",
    "fsmc-mj validate my_scenario.yaml": "placeholder my_scenario.yaml",
}


def _readme_cli_lines() -> list[str]:
    """Every command line of README's bash blocks that calls fsmc-mj, comments cut,
    except the install-and-run lines (a new venv each: CI runs them, `.ci/run`)."""
    blocks = re.findall(r"```bash\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    lines = [re.sub(r"\s+#.*$", "", line) for block in blocks for line in block.splitlines()]
    return [line for line in lines
            if "fsmc-mj" in line and not line.startswith("python3 -m venv")]


def test_every_readme_line_is_run_or_says_why_not():
    lines = _readme_cli_lines()
    assert len(lines) == len(set(lines)) > len(NOT_RUN)
    assert set(NOT_RUN) <= set(lines), set(NOT_RUN) - set(lines)


def test_readme_commands_run_on_a_fresh_clone(tmp_path):
    """Each README line not in `NOT_RUN`, verbatim, in a folder laid out as a fresh clone
    (the scenarios, the benchmark suites and the empty logs/ the repository holds), in
    README's order."""
    shutil.copytree(ROOT / "scenarios", tmp_path / "scenarios")
    shutil.copytree(ROOT / "benchmarks", tmp_path / "benchmarks")  # the shipped suites
    (tmp_path / "logs").mkdir()
    bin_dir = Path(sys.executable).parent
    assert shutil.which("fsmc-mj", path=str(bin_dir)), "fsmc-mj is not installed here"
    env = {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"}
    for line in _readme_cli_lines():
        if line in NOT_RUN:
            continue
        done = subprocess.run(line, shell=True, cwd=tmp_path, env=env, capture_output=True,
                              text=True, timeout=300)
        assert done.returncode == 0, f"{line}: {done.stderr[-2000:]}"
