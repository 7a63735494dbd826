"""The test-suite mini study (2 users × 2 modes × 1 transport), run once per session."""

from pathlib import Path

import pytest

from cowlift_drake.study.runner import run_study

MINI = Path(__file__).parent / "data" / "mini_study.yaml"
TABLES = ("table_time.csv", "table_height.csv", "table_variability.csv",
          "table_speed_override.csv", "table_runs.csv", "table_time.md", "indexes.json")


@pytest.fixture(scope="session")
def mini_a(tmp_path_factory):
    """The mini study run from scratch with 2 worker processes."""
    out = tmp_path_factory.mktemp("mini_a")
    result = run_study(MINI, out, workers=2)
    return out, result


class Interrupt(Exception):
    """Raised by :func:`stop_after`'s callback, like Ctrl-C between two runs."""


def stop_after(n: int, finished: list[str]):
    """An ``on_result`` callback of ``run_study``/``run_sweep`` that appends each finished run's
    id to ``finished`` and raises :class:`Interrupt` after the ``n``-th."""
    def on_result(run_id: str, status: str) -> None:
        finished.append(run_id)
        if len(finished) == n:
            raise Interrupt
    return on_result
