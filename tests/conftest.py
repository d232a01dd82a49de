"""Shared test helpers."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


def base_scenario(**changes) -> dict:
    """A short fault-free scenario as a mapping; keyword arguments replace top-level keys."""
    doc = {
        "name": "test",
        "duration": 2.0,
        "timestep": 0.001,
        "initial": {"q": [1.0, 0.0], "qdot": [0.0, 0.0]},
        "reference": {"kind": "paper_sinusoid"},
        "controller": {"kind": "pd"},
    }
    doc.update(changes)
    return doc


@pytest.fixture
def scenario_dir() -> Path:
    return SCENARIOS
