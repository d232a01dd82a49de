"""The README's commands are the ones CI runs; the docs name what exists."""

from __future__ import annotations

import re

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
