"""Suite-wide test configuration: which tests share a pytest-xdist worker.

With ``pytest -n 2 --dist loadgroup`` (optional; CI runs the suite sequentially) the tests are spread over two
worker processes, except the groups below, each of which runs on one worker in file order:

- ``realtime``: everything under ``tests/hardware`` and ``tests/lab`` — the multi-process
  real-time tests (bridges, doubles, LCM, UDP, serial ptys, LSL discovery) run one at a time, so
  two of them never compete for the cores or see each other's multicast traffic;
- ``study``: everything under ``tests/study`` — they share the session-scoped mini study
  (``tests/study/conftest.py``), which is then computed once, not once per worker.
"""

from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
GROUPS = {"hardware": "realtime", "lab": "realtime", "study": "study"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        try:
            top = Path(str(item.fspath)).resolve().relative_to(TESTS).parts[0]
        except ValueError:
            continue
        group = GROUPS.get(top)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))
