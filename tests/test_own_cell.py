"""A user's own cell (issue 27): model files beside the scenario, the user's own package, the
example in ``examples/own_cell``.

Each scenario here is a copy of ``examples/own_cell`` in a temporary folder (its own SDF
files, its own ``package.xml``, a nested directives file with a relative path, the shipped
demonstration copied beside it), loaded, planned and run from another working directory.
"""

import shutil
from pathlib import Path

import pytest

from cowlift_drake.cli import main as cowlift_main
from cowlift_drake.errors import ScenarioError
from cowlift_drake.paths import DEFAULT_SCENARIO, REPO_ROOT
from cowlift_drake.scenario import load_scenario
from cowlift_drake.workcell import build_workcell_model

EXAMPLE = REPO_ROOT / "examples" / "own_cell"
OWN_MODELS = ("tool_stand", "post", "cable_tray")


def _copy_example(tmp_path: Path) -> Path:
    """``examples/own_cell`` copied to ``tmp_path/cell_copy`` with the demonstration beside
    the scenario (``demo: demo.csv``); the copied scenario's path."""
    folder = tmp_path / "cell_copy"
    shutil.copytree(EXAMPLE, folder)
    shutil.copy(DEFAULT_SCENARIO.parent / "demos" / "cowl_lip_demo.csv", folder / "demo.csv")
    path = folder / "scenario.yaml"
    text = path.read_text()
    assert "demo: ../../scenarios/demos/cowl_lip_demo.csv" in text
    path.write_text(text.replace("demo: ../../scenarios/demos/cowl_lip_demo.csv",
                                 "demo: demo.csv"))
    return path


def _instances(scenario) -> set[str]:
    plant = build_workcell_model(scenario.directives, packages=scenario.packages).plant
    return {n for n in OWN_MODELS if plant.HasModelInstanceNamed(n)}


def _error(path, overrides=None) -> str:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, overrides=overrides)
    message = str(info.value)
    assert "\n" not in message, message
    return message


def test_a_copied_cell_loads_plans_and_runs_from_another_working_directory(tmp_path,
                                                                           monkeypatch):
    path = _copy_example(tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    scenario = load_scenario(Path("..") / "cell_copy" / "scenario.yaml")
    # the relative model path became a file:// URI of the copy; the package is the copy's
    model = next(d.add_model for d in scenario.directives
                 if d.add_model is not None and d.add_model.name == "tool_stand")
    assert model.file == (path.parent / "cell" / "tool_stand.sdf").as_uri()
    assert scenario.packages == [str(path.parent / "cell" / "package.xml")]
    # the nested file with a relative path (post.sdf) was inlined, its package URI kept
    files = [d.add_model.file for d in scenario.directives if d.add_model is not None]
    assert (path.parent / "cell" / "post.sdf").as_uri() in files
    assert "package://my_cell/cable_tray.sdf" in files
    assert _instances(scenario) == set(OWN_MODELS)

    out = tmp_path / "out"
    assert cowlift_main(["plan", "../cell_copy/scenario.yaml"]) == 0
    assert cowlift_main(["run", "../cell_copy/scenario.yaml", "--transport", "1", "--mode",
                         "dmp", "--out", str(out), "--quiet", "--no-html"]) == 0
    assert (out / "section_1_dmp" / "summary.json").is_file()


def test_the_shipped_example_plans_from_the_repository_root(monkeypatch):
    monkeypatch.chdir(REPO_ROOT)
    scenario = load_scenario("examples/own_cell/scenario.yaml")
    assert _instances(scenario) == set(OWN_MODELS)
    assert cowlift_main(["plan", "examples/own_cell/scenario.yaml"]) == 0


def test_absolute_paths_and_file_uris_keep_working(tmp_path):
    path = _copy_example(tmp_path)
    stand = path.parent / "cell" / "tool_stand.sdf"
    for given in (str(stand), stand.as_uri()):
        text = path.read_text().replace("file: cell/tool_stand.sdf", f"file: {given}")
        path.write_text(text)
        scenario = load_scenario(path)
        assert _instances(scenario) == set(OWN_MODELS)
        path.write_text(text.replace(f"file: {given}", "file: cell/tool_stand.sdf"))


def test_a_relative_path_in_set_resolves_against_the_scenarios_folder(tmp_path, monkeypatch):
    """As Drake's ``--scenario_text`` layering: an override is part of the scenario, so its
    relative paths resolve against the scenario's folder, not the working directory."""
    path = _copy_example(tmp_path)
    shutil.copy(path.parent / "cell" / "tool_stand.sdf", path.parent / "cell" / "stand_b.sdf")
    monkeypatch.chdir(tmp_path)       # not the scenario's folder
    scenario = load_scenario(path, overrides=["directives[1].add_model.file=cell/stand_b.sdf"])
    stand = next(d.add_model for d in scenario.directives
                 if d.add_model is not None and d.add_model.name == "tool_stand")
    assert stand.file == (path.parent / "cell" / "stand_b.sdf").as_uri()
    # and through the command line's --set
    assert cowlift_main(["plan", str(path), "--set",
                         "directives[1].add_model.file=cell/stand_b.sdf"]) == 0
    message = _error(path, ["directives[1].add_model.file=stand_b.sdf"])
    assert message == (f"{path}: directives[1].add_model.file: {path.parent / 'stand_b.sdf'} "
                       "does not exist")


def test_a_missing_file_is_one_line_naming_the_scenario_the_index_and_the_path(tmp_path,
                                                                               capsys):
    path = _copy_example(tmp_path)
    (path.parent / "cell" / "tool_stand.sdf").unlink()
    assert _error(path) == (f"{path}: directives[1].add_model.file: "
                            f"{path.parent / 'cell' / 'tool_stand.sdf'} does not exist")
    assert cowlift_main(["plan", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "directives[1].add_model.file" in err and (
        "Traceback" not in err)

    path = _copy_example(tmp_path / "b")
    (path.parent / "cell" / "post.sdf").unlink()
    nested = path.parent / "cell" / "obstacles.dmd.yaml"
    assert _error(path) == (f"{path}: directives[3].add_directives.file: {nested}: "
                            f"directives[0].add_model.file: {path.parent / 'cell' / 'post.sdf'} "
                            "does not exist")

    path = _copy_example(tmp_path / "c")
    (path.parent / "cell" / "obstacles.dmd.yaml").unlink()
    assert _error(path) == (f"{path}: directives[3].add_directives.file: "
                            f"{path.parent / 'cell' / 'obstacles.dmd.yaml'} does not exist")


def test_packages_are_checked_and_a_clash_is_refused(tmp_path):
    path = _copy_example(tmp_path)
    xml = path.parent / "cell" / "package.xml"
    # a folder holding a package.xml is taken too
    scenario = load_scenario(path, overrides=["packages=[cell]"])
    assert scenario.packages == [str(xml)]
    assert _error(path, ["packages=[nowhere/package.xml]"]) == (
        f"{path}: packages[0]: {path.parent / 'nowhere' / 'package.xml'} does not exist "
        "(expected a package.xml)")
    clash = path.parent / "clash"
    clash.mkdir()
    (clash / "package.xml").write_text(xml.read_text().replace("<name>my_cell</name>",
                                                               "<name>cowlift_models</name>"))
    message = _error(path, ["packages=[cell/package.xml, clash/package.xml]"])
    assert message.startswith(f"{path}: packages[1]: {clash / 'package.xml'} declares package "
                              "'cowlift_models', which clashes"), message
    twin = path.parent / "twin"
    twin.mkdir()
    shutil.copy(xml, twin / "package.xml")
    assert _error(path, ["packages=[cell/package.xml, twin/package.xml]"]) == (
        f"{path}: packages[1]: package 'my_cell' is already packages[0]")
    # a package:// URI of a package the scenario does not list
    message = _error(path, ["packages=[]"])
    assert message.startswith(f"{path}: directives[3].add_directives.file: "
                              f"{path.parent / 'cell' / 'obstacles.dmd.yaml'}: directives[2]"
                              ".add_model.file: package://my_cell/cable_tray.sdf: no package "
                              "named 'my_cell'"), message


def test_a_namespaced_directives_file_with_plain_paths_is_refused(tmp_path):
    path = _copy_example(tmp_path)
    text = path.read_text().replace("    file: cell/obstacles.dmd.yaml",
                                    "    file: cell/obstacles.dmd.yaml\n"
                                    "    model_namespace: obstacles")
    path.write_text(text)
    message = _error(path)
    assert "names files by plain paths" in message and "'obstacles'" in message, message


def test_the_default_scenario_is_unchanged():
    """The shipped scenario names its models by package:// URIs only: nothing is rewritten."""
    scenario = load_scenario(DEFAULT_SCENARIO)
    assert scenario.packages == []
    assert [d.add_directives.file for d in scenario.directives] == [
        "package://cowlift_models/workcell.dmd.yaml"]
