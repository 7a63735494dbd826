"""The hardware tests' shared fixtures (``scenario``, ``planned``: :mod:`tests.hardware_fixtures`)."""

from tests.hardware_fixtures import planned, scenario

__all__ = ["planned", "scenario"]
