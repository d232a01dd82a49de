"""The sensitivity studies: every variant is a valid scenario that changes what it says."""

from __future__ import annotations

import math

from fsmc_mj import load_scenario, paper
from fsmc_mj.paper import sensitivity


def test_every_variant_changes_its_cells_and_only_validly():
    profile = paper.load_profile("literal")
    cells = sensitivity._cells()
    assert len(cells) == 14 and {c.controller for c in cells} == {"smc", "fsmc"}
    for variant in sensitivity.VARIANTS:
        changed = 0
        for cell in cells:
            path = paper.paper_dir() / f"{cell.scenario}.yaml"
            base = load_scenario(path, paper.cell_overrides(cell, profile))
            varied = load_scenario(path, paper.cell_overrides(cell, profile)
                                   + variant.overrides(cell))
            changed += base.resolved() != varied.resolved()
        # band_settling reads another metric of the same runs; every other variant reruns.
        assert (changed == 0) == (variant.metric is not None), variant.name


def test_remaining_gain_reading():
    cell = paper.Cell("table1", "CGF60", "smc")
    assert sensitivity._remaining_gain(cell) == ["faults.0.value=0.6", "faults.1.value=0.6"]
    assert sensitivity._remaining_gain(paper.Cell("table2", "CDF50", "smc")) == []


def test_markdown_ratios():
    results = {"baseline": {"a": 2.0, "b": math.inf}, "v": {"a": 3.0, "b": 1.0}}
    text = sensitivity.markdown("sensitivity", results)
    assert "| a | 2 | ×1.5 |" in text and "| b | inf | = 1 |" in text


def test_finestep_overrides_are_valid_at_every_step():
    for dt in sensitivity.FINE_STEPS:
        for cell in sensitivity.FINE_CELLS:
            scenario = load_scenario(paper.paper_dir() / f"{cell.scenario}.yaml",
                                     sensitivity.fine_step(dt))
            assert scenario.timestep == dt and scenario.period == dt
            assert scenario.integrator == "rk4" and scenario.substeps == 1
    assert {c.table for c in sensitivity.FINE_CELLS} == {"table1", "table2"}
