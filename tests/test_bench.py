"""`fsmc-mj bench`: the summary keys of `--json` come from the sections that were run."""

from __future__ import annotations

import pytest

from fsmc_mj.tools import bench


def test_contract_keys_are_taken_from_their_sections():
    results = {
        "closed_loop": {"ratio": {"smc": 2.0, "fsmc": 3.0, "pd": 1.5},
                        "jaco": {"ratio": {"smc": 4.0, "fsmc": 5.0, "pd": 3.5}}},
        "recording": {"ratio_mcap": 1.1, "ratio_mcap_rrd": 1.2},
        "sweep": {"efficiency": 0.6},
        "paper": {"suite_wall_s": 12.5},
        "fractional": {"rows": [
            {"method": "soe", "channels": 2, "n": 1000, "us_per_step": 4.0},
            {"method": "soe", "channels": 2, "n": 600000, "us_per_step": 5.0},
            {"method": "soe", "channels": 1000, "n": 1000, "us_per_step": 90.0},
            {"method": "l1", "channels": 2, "n": 600000, "us_per_step": 300.0},
        ]},
    }
    assert bench.contract(results) == {
        "closed_loop_ratio": {"smc": 2.0, "fsmc": 3.0, "pd": 1.5},
        "closed_loop_ratio_jaco": {"smc": 4.0, "fsmc": 5.0, "pd": 3.5},
        "recorder_overhead": 1.2,
        "sweep_efficiency": 0.6,
        "paper_suite_s": 12.5,
        "fractional_flatness": 1.25,
        "fractional_flatness_n": [1000, 600000],
    }
    # A quick paper section has no suite time; absent sections give no keys.
    assert bench.contract({"paper": {"us_per_control_period": {}}}) == {}


def test_unknown_section_is_refused():
    with pytest.raises(ValueError, match="closed_loop, sweep"):
        bench.run("sweeps")
