"""Fixtures shared by the hardware tests: the default scenario and its first transport's plan,
each built once per test module. The multi-process test modules override ``scenario`` with
``procs.loop_scenario()`` (the default scenario at their loop period, ``procs.LOOP_PERIOD_S``);
``planned`` then follows it."""

import pytest

from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import load_scenario
from tests.procs import SCENARIO


@pytest.fixture(scope="module")
def scenario():
    """The default scenario (``cowlift_drake.paths.DEFAULT_SCENARIO``)."""
    return load_scenario(SCENARIO)


@pytest.fixture(scope="module")
def planned(scenario):
    """Transport 1 (index 0) of :func:`scenario`, planned in mode ``dmp``."""
    return TransportPlanner(scenario).plan(0, "dmp")
