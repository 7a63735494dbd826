"""Fixtures shared by test modules (the hardware tests' conftests import all three; a module
imports the ones it needs): the default scenario, its planner and its first transport's plan,
each built once per test module; ``planner`` and ``planned`` follow the module's own
``scenario`` where it defines one. The multi-process test modules override ``scenario`` with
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
def planner(scenario):
    """The :class:`TransportPlanner` of :func:`scenario`."""
    return TransportPlanner(scenario)


@pytest.fixture(scope="module")
def planned(planner):
    """Transport 1 (index 0) of :func:`scenario`, planned in mode ``dmp``."""
    return planner.plan(0, "dmp")
