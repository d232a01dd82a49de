"""The files fsmc-mj ships (models/, scenarios/) and their names.

A source checkout keeps them at the repository root; a wheel installs them inside the
package (pyproject.toml's force-include). `root` finds whichever is there, and every
lookup of a shipped file goes through it.

Shipped scenarios, sweeps and profiles have names, as dm_control's
``suite.load(domain, task)`` and Gymnasium's ``make(id)`` do: ``paper/cgf_40`` is
scenarios/paper/cgf_40.yaml, ``sweeps/cgf_fsmc_alpha`` is
scenarios/sweeps/cgf_fsmc_alpha.yaml, the profile ``calibrated`` is
scenarios/paper/profiles/calibrated.yaml. A path that exists wins over a name.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from fsmc_mj.core.errors import UserError

#: Per kind: each folder under scenarios/ that holds files of that kind (only its own
#: ``*.yaml``, not its subfolders), and the prefix of their names.
FOLDERS: dict[str, dict[str, str]] = {
    "scenario": {"paper": "paper/", "examples": "examples/", "jaco": "jaco/"},
    "sweep": {"sweeps": "sweeps/"},
    "profile": {"paper/profiles": ""},
}


def root() -> Path:
    """The folder holding models/ and scenarios/: the source tree, else the package."""
    package = Path(__file__).resolve().parents[1]  # fsmc_mj/, this file is in fsmc_mj/core/
    for candidate in (package.parents[1], package):
        if (candidate / "models").is_dir() and (candidate / "scenarios").is_dir():
            return candidate
    raise FileNotFoundError(f"models/ and scenarios/ are missing from {package}")


def path(*parts: str) -> Path:
    """A shipped file or folder, e.g. ``path("models", "two_link.xml")``."""
    return root().joinpath(*parts)


@dataclass(frozen=True)
class Entry:
    """One named shipped file."""

    kind: str
    name: str
    path: Path

    @property
    def description(self) -> str:
        """The file's ``description:`` key (every shipped file has one)."""
        from fsmc_mj.core.yamlfiles import load_yaml

        data = load_yaml(self.path.read_text(encoding="utf-8"))
        return " ".join(str(data.get("description", "")).split())


def entries(kind: str | None = None) -> list[Entry]:
    """Every shipped file of ``kind`` (default: every kind), by kind then name."""
    scenarios = root() / "scenarios"
    return [
        Entry(k, prefix + file.stem, file)
        for k in (FOLDERS if kind is None else (kind,))
        for folder, prefix in FOLDERS[k].items()
        for file in sorted((scenarios / folder).glob("*.yaml"))
    ]


def find(name: str, kind: str) -> Path | None:
    """The shipped file of ``kind`` named ``name`` (``.yaml`` may be given), or None."""
    name = name.removesuffix(".yaml")
    return next((e.path for e in entries(kind) if e.name == name), None)


def resolve(arg: str | Path, kind: str) -> Path:
    """The file ``arg`` stands for: itself when it exists, else the shipped file of
    ``kind`` of that name; `UserError` when it is neither."""
    given = Path(arg)
    try:
        if given.exists():
            return given
    except (OSError, ValueError):  # too long for the OS, a NUL byte: its reader says so
        return given
    found = find(str(arg), kind)
    if found is None:
        raise UserError(f"no such file, nor a shipped {kind} of that name "
                        "(`fsmc-mj list` shows them)", file=str(arg))
    return found
