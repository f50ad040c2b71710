"""Fixtures shared by the tests."""

from __future__ import annotations

import pytest
from factories import SCENARIOS, small_dict

import pursuit_nlp as pn


@pytest.fixture
def small() -> pn.Scenario:
    return pn.load_scenario(small_dict())


@pytest.fixture(scope="session")
def fig4() -> pn.Scenario:
    return pn.load_scenario(SCENARIOS / "paper_fig4.yaml")
