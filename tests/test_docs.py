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
