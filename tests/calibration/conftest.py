"""The hardware tests' shared fixtures (:mod:`tests.fixtures`)."""

from tests.fixtures import planned, planner, scenario

__all__ = ["planned", "planner", "scenario"]
