"""Shared fixtures of the Python tests: short scenarios (so episodes end within a test) built
from the built-in ``randomized`` scenario as a dict."""

from __future__ import annotations

import tomllib
from typing import Any

import pytest

import valveless


def short_scenario(duration_s: float = 1.0) -> dict[str, Any]:
    """The built-in ``randomized`` scenario as a dict, cut to ``duration_s`` (its mid-run shaft
    speed step dropped, since it would fall after the end)."""
    scenario = tomllib.loads(valveless.scenario_text("randomized"))
    scenario["duration_s"] = duration_s
    scenario.pop("shaft_speed_steps", None)
    return scenario


@pytest.fixture
def short() -> dict[str, Any]:
    """A 1 s (50-period) randomized scenario."""
    return short_scenario(1.0)
