"""The shared vocabulary at the bottom of the package imports nothing of the package but itself,
including imports inside functions (an AST walk, not an import-time check)."""

import ast
from pathlib import Path

import pytest

import cowlift_drake
from cowlift_drake.modes import MODES, get_mode, mode_label, parse_mode, planner_of

PACKAGE = Path(cowlift_drake.__file__).parent
VOCABULARY = {"cowlift_drake.modes", "cowlift_drake.fileio", "cowlift_drake.station.ports",
              "cowlift_drake.errors"}


def _package_imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
        elif isinstance(node, ast.ImportFrom) and node.level > 0:
            out.add("cowlift_drake.<relative>")
    return {m for m in out if m == "cowlift_drake" or m.startswith("cowlift_drake.")}


@pytest.mark.parametrize("module", sorted(VOCABULARY))
def test_vocabulary_imports_only_vocabulary(module):
    path = PACKAGE / (module.removeprefix("cowlift_drake.").replace(".", "/") + ".py")
    assert _package_imports(path) <= VOCABULARY - {module}


def test_station_modules_do_not_import_each_other():
    assert "cowlift_drake.station.simulated" not in _package_imports(
        PACKAGE / "link" / "station.py")


def test_the_mode_table():
    assert [m.name for m in MODES] == ["dmp", "bitrrt", "dmp_v", "bitrrt_v"]
    assert parse_mode("DMP_V") == ("dmp", True) and planner_of("bitrrt_v") == "bitrrt"
    assert get_mode("bitrrt").label == "BiTRRT" and mode_label("other") == "other"
    with pytest.raises(cowlift_drake.errors.CowliftError, match="unknown mode 'fast'"):
        get_mode("fast")
