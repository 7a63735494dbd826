"""Scenario loading: the shipped scenario, and one specific error per malformed file."""

from pathlib import Path

import pytest

from cowlift_drake.errors import ScenarioError
from cowlift_drake.paths import DEFAULT_SCENARIO
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import load_scenario

DATA = Path(__file__).parent / "data" / "scenarios"


def test_default_scenario_loads_with_documented_defaults():
    s = load_scenario(DEFAULT_SCENARIO)
    assert len(s.transports) == 3
    assert [t.name for t in s.transports] == ["section_1", "section_2", "section_3"]
    assert s.limits.tcp_speed_m_s == pytest.approx(0.20)
    assert s.limits.tcp_speed_cap_m_s == pytest.approx(0.25)
    assert s.dmp.n_basis == 50 and s.dmp.formulation == "robust"
    assert s.demo_path.is_file()
    assert s.simulation.controller_period_s == pytest.approx(0.004)
    assert s.simulation.scaling_period_s == pytest.approx(0.01)


# (file, fragments the message must contain): each names the file and the field path.
LOAD_ERRORS = [
    ("unknown_key.yaml", ["unknown key 'bogus_key'"]),
    ("wrong_type.yaml", ["dmp.n_basis", "expected an integer", "'fifty'"]),
    ("missing_demo.yaml", ["demo:", "no_such_demo.csv", "does not exist"]),
    ("cap_above_iso.yaml", ["limits.tcp_speed_cap_m_s", "ISO 10218"]),
    ("speed_above_cap.yaml", ["limits.tcp_speed_m_s", "above the cap"]),
    ("short_xyz.yaml", ["transports[0].pick.xyz", "expected 3 numbers"]),
    ("no_transports.yaml", ["transports", "at least one"]),
    ("bad_formulation.yaml", ["dmp.formulation", "'fancy'"]),
    ("one_basis.yaml", ["dmp.n_basis", "≥ 2"]),
    ("negative_step.yaml", ["simulation.time_step_s", "positive"]),
    ("zero_scaling_period.yaml", ["simulation.scaling_period_s", "positive"]),
    ("short_joint_config.yaml", ["transports[0].q_start_deg", "expected 6 numbers"]),
    ("not_yaml.yaml", ["not valid YAML"]),
    ("no_such_file.yaml", ["does not exist"]),
]


@pytest.mark.parametrize(("name", "fragments"), LOAD_ERRORS, ids=[e[0] for e in LOAD_ERRORS])
def test_malformed_scenario_is_rejected_with_its_specific_message(name, fragments):
    with pytest.raises(ScenarioError) as info:
        load_scenario(DATA / name)
    message = str(info.value)
    assert name in message  # names the file
    for fragment in fragments:
        assert fragment in message, message


# Errors that need the model: raised when the planner builds the workcell or resolves a transport.
MODEL_ERRORS = [
    ("bad_model.yaml", None, ["bad_model.yaml", "directives"]),
    ("unreachable_pose.yaml", 2, ["unreachable_pose.yaml", "transports[2].place", "out of reach"]),
    ("unknown_frame.yaml", 0, ["transports[0].pick.frame", "table::nowhere"]),
    ("joint_out_of_range.yaml", 0, ["transports[0]", "joint 1", "outside its range"]),
]


@pytest.mark.parametrize(("name", "index", "fragments"), MODEL_ERRORS,
                         ids=[e[0] for e in MODEL_ERRORS])
def test_model_level_errors_name_file_and_field(name, index, fragments):
    scenario = load_scenario(DATA / name)
    with pytest.raises(ScenarioError) as info:
        planner = TransportPlanner(scenario)
        planner.query(index)
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, message
