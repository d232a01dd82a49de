"""The paper's experiments: which scenario file each table column is, under which
laws, what the application writes (docs/reproduction.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from fsmc_mj.core import shipped

CONTROLLERS: tuple[str, ...] = ("smc", "fsmc", "pd")
LABELS = {"smc": "SMC", "fsmc": "FSMC", "pd": "PD"}

#: Table → column → scenario file stem in scenarios/paper/.
EXPERIMENTS: dict[str, dict[str, str]] = {
    "table1": {"CGF60": "cgf_60", "CGF40": "cgf_40", "CGF20": "cgf_20"},
    "table2": {"CDF50": "cdf_50", "CDF100": "cdf_100", "CDF200": "cdf_200", "CDF300": "cdf_300"},
    "hardware": {"GAIN80": "hw_gain_80", "OFFSET300": "hw_offset_300"},
}
#: Metrics shown for the hardware extremes (Figs. 6, 7: ripple of the control output).
HARDWARE_METRICS = ("tv_per_s", "hf_power_share", "peak_torque", "max_steady_error")
#: Override groups of a profile: every cell, step-reference cells (Table 2),
#: sinusoid-reference cells (Table 1 and the hardware extremes), one controller.
GROUPS = ("all", "step", "sinusoid", *CONTROLLERS)
#: The kind of the two fault entries of each experiment's scenario file.
FAULT_KINDS: dict[str, Literal["gain", "offset"]] = {
    "CGF60": "gain", "CGF40": "gain", "CGF20": "gain", "GAIN80": "gain",
    "CDF50": "offset", "CDF100": "offset", "CDF200": "offset", "CDF300": "offset",
    "OFFSET300": "offset",
}
#: The files `write_outputs` writes into the report folder.
REPORT_FILES = ("report.md", "report.json", "cells.csv")
#: The PNG files `fsmc_mj.paper.figures.write_figures` writes there (Figs. 3, 4, 6, 7).
FIGURE_FILES = ("fig3_cgf_errors.png", "fig4_cdf_errors.png", "fig6_gain80_torque.png",
                "fig7_offset300_torque.png")
#: The file that marks a log folder as written by `run_replacing_logs` (written last).
LOG_MARKER = ".fsmc-mj-paper-logs"


def paper_dir() -> Path:
    """scenarios/paper, where `fsmc_mj.core.shipped` finds the shipped files."""
    return shipped.path("scenarios", "paper")
