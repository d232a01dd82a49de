"""Profiles (which values a run of the suite uses), fault-model readings and the
paper's expected values: the files of scenarios/paper/profiles/ and
scenarios/paper/check/expected.yaml, validated like scenario files."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, PrivateAttr

from fsmc_mj.core import shipped
from fsmc_mj.core.errors import UserError
from fsmc_mj.core.scenario import (
    NAME_MAX,
    NAME_PATTERN,
    M,
    OffsetOn,
    OverrideError,
    RhoOn,
    Strict,
    error_at,
    name_from_file,
    validated,
)
from fsmc_mj.core.yamlfiles import line_index, parse_yaml, read_text
from fsmc_mj.paper.cells import all_cells, cell_groups, cell_overrides
from fsmc_mj.paper.experiments import paper_dir

JointValues = dict[Literal["joint1", "joint2"], float]


class LooserCell(Strict):
    """A cell held to a looser tolerance, and why."""

    cell: str = Field(pattern=r"^table[12]\.\w+\.(SMC|FSMC)\.joint[12]$")
    tolerance: float = Field(gt=1.0)
    reason: str = Field(min_length=10)


class Expected(Strict):
    """scenarios/paper/check/expected.yaml: the paper's values and the check's tolerances."""

    metric: dict[Literal["table1", "table2"], str]
    tolerance: float = Field(gt=1.0)
    table1: dict[str, dict[Literal["SMC", "FSMC"], JointValues]]
    table2: dict[str, dict[Literal["SMC", "FSMC"], JointValues]]
    exceptions: list[LooserCell] = Field(default_factory=list)

    def paper(self, table: str, column: str, label: str, joint: str) -> float | None:
        values = getattr(self, table, {}) if table in ("table1", "table2") else {}
        return values.get(column, {}).get(label, {}).get(joint)

    def log_ratio(self, ours: float, table: str, column: str, label: str,
                  joint: str) -> float | None:
        """ln(ours / paper) of one cell and joint; None when the two cannot be compared
        (no paper value, or ours missing, not finite or not positive)."""
        target = self.paper(table, column, label, joint)
        if not target or not math.isfinite(ours) or ours <= 0:
            return None
        return math.log(ours / target)

    def tolerance_of(self, cell: str) -> float:
        return next((x.tolerance for x in self.exceptions if x.cell == cell), self.tolerance)


class Reading(Strict):
    """A fault-model reading of the paper (docs/reproduction.md "Fault-model readings").

    ``rho_on``: where a gain fault's ρ enters (``applied`` torque — the paper's text
    —, the controller's nominal ``model``, or ``both``); ``offset_on``: where T_off
    enters (``applied``: ρ u + T_off, the paper's text; ``command``: ρ (u + T_off));
    ``cgf``: "CGF x %" read as a ``loss`` (ρ = 1 − x, the scenario files) or as the
    ``remaining`` gain (ρ = x). The defaults are the paper's text (docs/reproduction.md).
    """

    rho_on: RhoOn = "applied"
    offset_on: OffsetOn = "applied"
    cgf: Literal["loss", "remaining"] = "loss"


#: The named readings `--reading` and `--compare-readings` know, default first.
READINGS: dict[str, Reading] = {
    "paper_text": Reading(),
    "rho_model": Reading(rho_on="model"),
    "rho_both": Reading(rho_on="both"),
    "offset_command": Reading(offset_on="command"),
    "cgf_remaining": Reading(cgf="remaining"),
    "cgf_remaining+rho_model": Reading(cgf="remaining", rho_on="model"),
    "cgf_remaining+rho_both": Reading(cgf="remaining", rho_on="both"),
}


def reading_named(name: str) -> Reading:
    """The `READINGS` entry ``name``; `UserError` naming the choices otherwise."""
    if name not in READINGS:
        raise UserError(f"--reading: unknown reading {name!r} "
                        f"(expected one of {', '.join(READINGS)})")
    return READINGS[name]


def reading_name(reading: Reading) -> str:
    """The `READINGS` name of ``reading`` (every combination of values has none)."""
    return next((n for n, r in READINGS.items() if r == reading), json.dumps(
        reading.model_dump()))


def profile_label(profile: Profile) -> str:
    """``NAME``, or ``NAME.READING`` when the profile runs under another reading than
    the paper's text: the name of its study files and generated doc sections."""
    name = reading_name(profile.reading)
    return profile.name if name == "paper_text" else f"{profile.name}.{name}"


class Profile(Strict):
    """A reproduction profile: scenario overrides per group (`GROUPS`) and a `Reading`.

    ``name`` follows the rule of scenario names (it names the report folder and the
    study files); a profile file without one is named after the file.
    """

    name: str = Field(min_length=1, max_length=NAME_MAX, pattern=NAME_PATTERN)
    description: str = ""
    overrides: dict[Literal["all", "step", "sinusoid", "smc", "fsmc", "pd"],
                    dict[str, Any]] = Field(default_factory=dict)
    reading: Reading = Reading()
    #: Where each override comes from (paper equation or the textbook example).
    sources: dict[str, str] = Field(default_factory=dict)
    #: Provenance of a fitted profile (command, objective, fitted and held-out cells).
    fit: dict[str, Any] = Field(default_factory=dict)
    #: Loaded by name from the shipped files (or ``literal``): only such a profile
    #: writes generated sections of docs/reproduction.md (`write_profile_section`).
    _shipped: bool = PrivateAttr(default=False)


def _read(model: type[M], path: Path, defaults: dict[str, Any] | None = None) -> M:
    """A data file of the paper application, read and validated like a scenario file
    (``defaults`` fill keys the file leaves out)."""
    data, index = parse_yaml(read_text(path), str(path))
    if isinstance(data, dict) and defaults:
        data = {**defaults, **data}
    return validated(model, data, index, str(path))


def load_expected(path: Path | None = None) -> Expected:
    path = path or paper_dir() / "check" / "expected.yaml"
    return _read(Expected, path)


def profile_names() -> list[str]:
    """``literal`` and the name of every shipped profile file."""
    return ["literal", *(e.name for e in shipped.entries("profile"))]


def load_profile(name: str, directory: Path | None = None) -> Profile:
    """A profile by name or path: ``literal`` (no overrides); a profile file at the path
    ``name``; else the shipped profile ``name`` (``calibrated``: written by ``fsmc-mj
    calibrate``; ``template``: hand-written), or ``NAME.yaml`` in ``directory``."""
    if name == "literal":
        literal = Profile(
            name="literal",
            description="every value the paper states; omitted values at the documented "
            "defaults (docs/reproduction.md)",
        )
        literal._shipped = True
        return literal
    if directory is not None:
        path = directory / f"{name}.yaml"
        if not path.is_file():
            hint = ": run `fsmc-mj calibrate` first" if name == "calibrated" else ""
            raise UserError(f"profile file missing{hint}", file=str(path))
    else:
        try:
            given = Path(name) if Path(name).is_file() else None
        except (OSError, ValueError):  # too long for the OS, a NUL byte: not a file
            given = None
        found = given or shipped.find(name, "profile")
        if found is None:
            raise UserError(f"unknown profile {name!r} (expected a profile file or one of "
                            f"{', '.join(profile_names())})")
        path = found
    profile = _read(Profile, path, {"name": name_from_file(path)})
    _check_overrides(profile, path)
    profile._shipped = directory is None and given is None
    return profile


def _check_overrides(profile: Profile, path: Path) -> None:
    """Validate every cell under the profile; a mistake in one of its overrides is
    blamed on the line of the profile file that sets it, not on the scenario file."""
    from fsmc_mj.core.scenario import load_scenario

    for cell in all_cells():
        try:
            load_scenario(paper_dir() / f"{cell.scenario}.yaml", cell_overrides(cell, profile))
        except OverrideError as exc:
            # The group applied last wins, as in `cell_overrides`.
            culprits = {text.partition("=")[0] for text in exc.overrides}
            setters = [(group, key) for group in reversed(cell_groups(cell))
                       for key in profile.overrides.get(group, {}) if key in culprits]
            if not setters:
                raise
            index = line_index(path.read_text(), str(path))
            raise error_at(exc.message, str(path), index, ("overrides", *setters[0])) from None
