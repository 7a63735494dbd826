"""The scenario's Drake sections: ``plant:`` (MultibodyPlantConfig) and ``simulator:``
(SimulatorConfig), their layering over the scenario defaults, the former
``simulation.time_step_s`` and the checks Drake itself would only make late (or never)."""

from __future__ import annotations

from pathlib import Path

import pytest
from pydrake.multibody.plant import MultibodyPlant, MultibodyPlantConfig
from pydrake.systems.analysis import ExtractSimulatorConfig, SimulatorConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from cowlift_drake.errors import ScenarioError
from cowlift_drake.execution import make_simulator
from cowlift_drake.scenario import Scenario, load_scenario
from cowlift_drake.station.simulated import add_scene

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "scenarios" / "cowl_lip_transport.yaml"


def _scenario_file(tmp_path: Path, extra: str) -> Path:
    """The default scenario with its ``simulation:``/``plant:`` sections replaced by ``extra``."""
    text = SCENARIO.read_text()
    head = text.split("\nsimulation:")[0]
    path = tmp_path / "scenario.yaml"
    path.write_text(head.replace("demos/", f"{SCENARIO.parent}/demos/") + "\n" + extra)
    return path


def test_defaults_are_the_documented_ones():
    s = Scenario()
    assert s.plant.time_step == 0.004
    assert s.plant.discrete_contact_approximation == "lagged"
    # everything else is Drake's default
    drake = MultibodyPlantConfig()
    assert s.plant.penetration_allowance == drake.penetration_allowance
    assert s.plant.contact_model == drake.contact_model
    assert repr(s.simulator) == repr(SimulatorConfig())
    loaded = load_scenario(SCENARIO)
    assert loaded.plant.time_step == 0.004 and loaded.simulation.time_step_s is None


def test_a_partial_plant_section_keeps_the_scenario_defaults(tmp_path):
    path = _scenario_file(tmp_path, "plant:\n  penetration_allowance: 0.002\n")
    s = load_scenario(path)
    assert s.plant.penetration_allowance == 0.002
    assert s.plant.time_step == 0.004            # the scenario's default, not Drake's 1 ms
    assert s.plant.discrete_contact_approximation == "lagged"
    s = load_scenario(SCENARIO, overrides=["plant.stiction_tolerance=0.001"])
    assert s.plant.stiction_tolerance == 0.001 and s.plant.time_step == 0.004


def test_the_former_time_step_field_moves_into_the_plant_section(tmp_path):
    path = _scenario_file(tmp_path, "simulation:\n  time_step_s: 0.002\n")
    s = load_scenario(path)
    assert s.plant.time_step == 0.002
    assert s.simulation.time_step_s is None       # one home for the plant step
    # the same value in both places is fine; different values are refused, naming both
    same = _scenario_file(tmp_path, "simulation: {time_step_s: 0.002}\nplant: {time_step: 0.002}\n")
    assert load_scenario(same).plant.time_step == 0.002
    both = _scenario_file(tmp_path, "simulation: {time_step_s: 0.002}\nplant: {time_step: 0.001}\n")
    with pytest.raises(ScenarioError, match=r"simulation.time_step_s.*plant.time_step"):
        load_scenario(both)
    s = load_scenario(SCENARIO, overrides=["simulation.time_step_s=0.001"])
    assert s.plant.time_step == 0.001


@pytest.mark.parametrize(("override", "expected"), [
    ("plant.time_step=0", ["plant.time_step", "discrete step"]),
    ("plant.time_step=0.05", ["plant.time_step", "≤ 0.01"]),
    ("plant.discrete_contact_approximation=tamsi", ["plant.discrete_contact_approximation",
                                                    "SAP"]),
    ("plant.penetration_allowance=-1", ["plant.penetration_allowance", "≥ 0"]),
    ("plant.time_step=.nan", ["plant.time_step", "finite"]),
    ("simulator.integration_scheme=rk9", ["simulator.integration_scheme", "runge_kutta3"]),
    ("simulator.target_realtime_rate=-1", ["simulator.target_realtime_rate", "≥ 0"]),
    ("simulator.accuracy=0", ["simulator.accuracy", "positive"]),
    ("plant.no_such_key=1", ["plant", "no_such_key"]),
])
def test_bad_drake_section_values_are_refused_in_one_line(override, expected):
    with pytest.raises(ScenarioError) as info:
        load_scenario(SCENARIO, overrides=[override])
    message = str(info.value)
    assert "\n" not in message and str(SCENARIO) in message
    for word in expected:
        assert word in message, message


def test_the_station_plant_takes_the_plant_section():
    s = load_scenario(SCENARIO, overrides=["plant.time_step=0.002",
                                           "plant.discrete_contact_approximation=similar"])
    builder = DiagramBuilder()
    plant, _ = add_scene(builder, s)
    assert isinstance(plant, MultibodyPlant)
    assert plant.time_step() == 0.002
    assert plant.get_discrete_contact_approximation().name == "kSimilar"
    assert s.plant.time_step == 0.002   # add_scene works on a copy: the scenario is unchanged
    builder2 = DiagramBuilder()
    plant2, _ = add_scene(builder2, s, time_step_s=0.001)
    assert plant2.time_step() == 0.001 and s.plant.time_step == 0.002


def test_make_simulator_applies_the_simulator_section():
    builder = DiagramBuilder()
    builder.AddSystem(ConstantVectorSource([1.0]))
    diagram = builder.Build()
    config = SimulatorConfig(integration_scheme="explicit_euler", max_step_size=0.02,
                             target_realtime_rate=2.5, publish_every_time_step=True)
    sim = make_simulator(diagram, diagram.CreateDefaultContext(), config)
    assert sim.get_target_realtime_rate() == 2.5
    back = ExtractSimulatorConfig(sim)
    assert back.integration_scheme == "explicit_euler" and back.max_step_size == 0.02
    assert back.publish_every_time_step
    # a process that talks to hardware runs in real time whatever the section says
    rt = make_simulator(diagram, diagram.CreateDefaultContext(), config, realtime=True)
    assert rt.get_target_realtime_rate() == 1.0
