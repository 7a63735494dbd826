"""Issue 13: every bad scenario input is refused before anything runs, as one line naming the
file and the field, with exit status 2 and nothing written to ``--out``.

The generic tests walk every numeric field of the schema (so a field added later is covered,
and must be given a documented range in ``FIELD_RANGES``).
"""

import copy
import dataclasses
import math
import re
import typing
from pathlib import Path

import pytest
import yaml

from cowlift_drake import scenario as scenario_module
from cowlift_drake.cli import main
from cowlift_drake.errors import ScenarioError
from cowlift_drake.obstacles import ObstacleConfig
from cowlift_drake.paths import DEFAULT_SCENARIO
from cowlift_drake.scenario import (
    FIELD_RANGES,
    MIN_CAP_MARGIN_FRACTION,
    Scenario,
    load_scenario,
    validate_scenario,
)
from cowlift_drake.schema import numeric_field_paths
from cowlift_drake.systems.force_scaling import ForceProjectionSigmoid, ForceScalingParams

DATA = Path(__file__).parent / "data" / "scenarios"
NUMERIC_FIELDS = list(numeric_field_paths(Scenario))
#: Fields where a negative value is meaningful (positions, angles, forces with a direction).
SIGNED = {k for k, r in FIELD_RANGES.items() if r.lo < 0}


def _default_text() -> str:
    """The shipped scenario with its demo path made absolute (so it loads from tmp_path)."""
    return DEFAULT_SCENARIO.read_text().replace(
        "demo: demos/", f"demo: {DEFAULT_SCENARIO.parent}/demos/")


@pytest.fixture(scope="module")
def base_raw() -> dict:
    raw = yaml.safe_load(_default_text())
    raw["transports"][0]["q_start_deg"] = [60.0, 0.0, -10.0, 0.0, -80.0, -60.0]
    raw["transports"][0]["q_goal_deg"] = [-60.0, 0.0, -10.0, 0.0, -80.0, 60.0]
    raw["transports"][0]["pick"]["xyz"] = [0.0, 0.0, 0.0]
    raw["transports"][0]["pick"]["rpy_deg"] = [0.0, 0.0, 0.0]
    raw["transports"][0]["place"]["xyz"] = [0.0, 0.0, 0.0]
    raw["transports"][0]["place"]["rpy_deg"] = [0.0, 0.0, 0.0]
    raw.setdefault("limits", {})["joint_acceleration_rad_s2"] = [5.0] * 6
    raw["obstacles"] = [{"shape": "box", "size": [0.1, 0.1, 0.1], "xyz": [3.0, 3.0, 0.5],
                         "rpy_deg": [0.0, 0.0, 0.0]}]   # a list of records: give it one
    return raw


@pytest.fixture(scope="module")
def base_scenario() -> Scenario:
    s = load_scenario(DEFAULT_SCENARIO)
    t = s.transports[0]
    t.q_start_deg, t.q_goal_deg = [60.0, 0, -10, 0, -80, -60], [-60.0, 0, -10, 0, -80, 60]
    t.pick.xyz, t.pick.rpy_deg = [0.0] * 3, [0.0] * 3
    t.place.xyz, t.place.rpy_deg = [0.0] * 3, [0.0] * 3
    s.limits.joint_acceleration_rad_s2 = [5.0] * 6
    s.obstacles = [ObstacleConfig(xyz=[3.0, 3.0, 0.5])]     # a list of records: give it one
    s.wrench_compensation.payload_com_m = [0.0, 0.0, 0.1]   # optional list: give it items
    s.hardware.fanuc.world_offset_m = [0.0, 0.0, 0.370]      # (these too)
    s.hardware.fanuc.faceplate_rpy_deg = [180.0, -90.0, 0.0]
    validate_scenario(s)
    return s


def _parts(key: str) -> list[str]:
    """``"transports[].pick.xyz"`` → ``["transports", 0, "pick", "xyz"]`` (first list item)."""
    out: list = []
    for part in key.split("."):
        if part.endswith("[]"):
            out += [part[:-2], 0]
        else:
            out.append(part)
    return out


def _concrete(key: str, is_list: bool) -> str:
    """The field path an error names: list indices 0, and item 0 of a numeric list."""
    return key.replace("[]", "[0]") + ("[0]" if is_list else "")


def _set_obj(root, key: str, value, is_list: bool):
    parts = _parts(key)
    obj = root
    for p in parts[:-1]:
        obj = obj[p] if isinstance(p, int) else getattr(obj, p)
    if is_list:
        getattr(obj, parts[-1])[0] = value
    else:
        setattr(obj, parts[-1], value)


def _set_raw(root: dict, key: str, value, is_list: bool, default_len: int = 6):
    parts = _parts(key)
    obj = root
    for p in parts[:-1]:
        obj = obj[p] if isinstance(p, int) else obj.setdefault(p, {})
    name = parts[-1]
    if is_list:
        if name not in obj:
            obj[name] = [1.0] * default_len
        obj[name][0] = value
    else:
        obj[name] = value


def _bad_values(key: str) -> list:
    rule = FIELD_RANGES[key]
    values = [math.nan, math.inf, -math.inf]
    if key not in SIGNED:
        values.append(-1 if rule.integer else -1.0)
    if rule.hi < math.inf:
        values.append(rule.hi * 2 + 1)
    if rule.lo > 0:
        values.append(rule.lo / 2 if not rule.integer else int(rule.lo) - 1)
    return values


def test_every_numeric_field_has_a_documented_range():
    keys = [k for k, _ in NUMERIC_FIELDS]
    missing = [k for k in keys if k not in FIELD_RANGES]
    assert not missing, f"give these fields a range in scenario.FIELD_RANGES: {missing}"
    stale = sorted(set(FIELD_RANGES) - set(keys))
    assert not stale, f"FIELD_RANGES names fields the schema does not have: {stale}"
    assert len(keys) > 70


@pytest.mark.parametrize(("key", "tp"), NUMERIC_FIELDS, ids=[k for k, _ in NUMERIC_FIELDS])
def test_every_numeric_field_refuses_non_finite_and_out_of_range_values(base_scenario, key, tp):
    is_list = typing.get_origin(tp) is list
    where = _concrete(key, is_list)
    for value in _bad_values(key):
        s = copy.deepcopy(base_scenario)
        _set_obj(s, key, value, is_list)
        with pytest.raises(ValueError) as info:
            validate_scenario(s)
        assert str(info.value).startswith(where + ":"), (value, str(info.value))


@pytest.mark.parametrize(("key", "tp"), NUMERIC_FIELDS, ids=[k for k, _ in NUMERIC_FIELDS])
def test_every_numeric_field_is_checked_when_the_file_loads(tmp_path, base_raw, key, tp):
    is_list = typing.get_origin(tp) is list
    raw = copy.deepcopy(base_raw)
    if FIELD_RANGES[key].integer:
        bad = -1                        # no integer field takes negatives
    else:
        bad = -math.inf if key in SIGNED else -1.0
    default_len = FIELD_RANGES[key].length or 6
    _set_raw(raw, key, bad, is_list, default_len)
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert message.startswith(f"{path.resolve()}: {_concrete(key, is_list)}:"), message
    assert "\n" not in message


def test_the_base_of_the_generic_tests_is_valid(tmp_path, base_raw):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(base_raw, sort_keys=False))
    load_scenario(path)


def test_numbers_inside_the_model_directives_must_be_finite(tmp_path):
    text = _default_text().replace(
        "    file: package://cowlift_models/workcell.dmd.yaml\n",
        "    file: package://cowlift_models/workcell.dmd.yaml\n"
        "- add_frame: {name: extra, X_PF: {base_frame: world, translation: [0, .nan, 0]}}\n")
    path = _write(tmp_path, text)
    with pytest.raises(ScenarioError, match=r"directives\[1\]\.add_frame\.X_PF\.translation\[1\]: "
                                            r"expected a finite number, got nan"):
        load_scenario(path)


# ---- one line, exit 2, file and field named, nothing written ---------------------------------

def _write(tmp_path: Path, text: str, name: str = "scenario.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _refused(capsys, tmp_path, argv, *fragments):
    out = tmp_path / "out"
    code = main([*argv, "--out", str(out)])
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert code == 2, captured
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in err, err
    assert not out.exists() or not any(out.iterdir())
    return err


@pytest.mark.parametrize(("section", "fragment"), [
    ("velocity_scaling:\n  deadband_N: -5\n", "velocity_scaling.deadband_N: expected a finite number ≥ 0"),
    ("ft_sensor:\n  force_range_N: -300\n", "ft_sensor.force_range_N: expected a positive finite number"),
    ("wrench_compensation:\n  bias: [0, 0, 0, 0, .inf, 0]\n", "wrench_compensation.bias[4]"),
    ("human:\n  stiffness_N_m: .nan\n", "human.stiffness_N_m"),
    ("hardware:\n  connect_timeout_s: .inf\n", "hardware.connect_timeout_s"),
    ("dmp:\n  path_dt_s: 0.5\n", "dmp.path_dt_s"),
    ("driver:\n  kp: [1, 1, 1, 1, 1, -1]\n", "driver.kp[5]"),
    ("velocity_scaling:\n  deadband_N: 400\n", "velocity_scaling.deadband_N"),
    ("wrench_compensation:\n  bias: [0, 0, 0, 0, 0, 500]\n", "wrench_compensation.bias[5]"),
])
def test_known_slip_throughs_are_refused_by_plan(capsys, tmp_path, section, fragment):
    text = _default_text()
    if section.startswith("dmp:"):  # the shipped file has a dmp section: change it there
        text = text.replace("  path_dt_s: 0.01", "  path_dt_s: 0.5")
        section = ""
    path = _write(tmp_path, text + section)
    _refused(capsys, tmp_path, ["plan", str(path)], str(path.resolve()), fragment)


def test_unknown_robot_model_instance_is_refused_before_planning(capsys, tmp_path):
    path = _write(tmp_path, _default_text().replace(
        "robot_model_instance: crx25ia", "robot_model_instance: ur5"))
    _refused(capsys, tmp_path, ["plan", str(path)], str(path.resolve()),
             "robot_model_instance: 'ur5'", "'crx25ia'")


def test_robot_model_instance_other_than_the_planned_robot_is_refused(tmp_path):
    path = _write(tmp_path, _default_text().replace(
        "robot_model_instance: crx25ia", "robot_model_instance: ft300"))
    with pytest.raises(ScenarioError, match=r"robot_model_instance: 'ft300': expected 'crx25ia'"):
        load_scenario(path)


def test_a_scene_without_the_station_frames_is_refused_before_planning(capsys, tmp_path):
    text = _default_text().replace(
        "- add_directives:\n    file: package://cowlift_models/workcell.dmd.yaml\n",
        "- add_model:\n    name: crx25ia\n    file: package://cowlift_models/crx25ia/crx25ia.urdf\n"
        "- add_weld: {parent: world, child: crx25ia::base_link}\n"
        "- add_model:\n    name: table\n    file: package://cowlift_models/table/table.sdf\n"
        "- add_weld: {parent: world, child: table::origin}\n"
        "- add_model:\n    name: fixture\n    file: package://cowlift_models/fixture/fixture.sdf\n"
        "- add_weld: {parent: world, child: fixture::origin}\n")
    path = _write(tmp_path, text)
    _refused(capsys, tmp_path, ["plan", str(path)], str(path.resolve()), "directives",
             "'gripper::tcp'")


@pytest.mark.parametrize(("name", "fragment"), [
    ("../../elsewhere", "transports[1].name: '../../elsewhere': expected letters"),
    ("section_1", "transports[1].name: 'section_1' is also transports[0]'s name"),
])
def test_transport_names_are_safe_file_names_and_unique(capsys, tmp_path, name, fragment):
    path = _write(tmp_path, _default_text().replace("name: section_2", f"name: {name}"))
    _refused(capsys, tmp_path, ["plan", str(path)], str(path.resolve()), fragment)


# ---- the YAML layer -------------------------------------------------------------------------

@pytest.mark.parametrize(("text", "key", "line", "first"), [
    ("limits: {tcp_speed_m_s: 0.1}\nlimits: {tcp_speed_m_s: 0.2}\n", "limits", 2, 1),
    ("dmp:\n  n_basis: 40\n  alpha_y: 25\n  n_basis: 50\n", "dmp.n_basis", 4, 2),
    ("transports:\n- name: a\n  pick: {frame: x, frame: y}\n", "transports[0].pick.frame", 3, 3),
])
def test_duplicate_keys_are_refused_with_line_and_key_path(capsys, tmp_path, text, key, line,
                                                           first):
    path = _write(tmp_path, text)
    _refused(capsys, tmp_path, ["plan", str(path)], str(path.resolve()),
             f"{key}: duplicate key at line {line} (first given at line {first})")


def test_the_default_scenario_with_a_second_limits_block_is_refused(capsys, tmp_path):
    path = _write(tmp_path, _default_text() + "limits:\n  tcp_speed_m_s: 0.1\n")
    _refused(capsys, tmp_path, ["run", str(path)], "limits: duplicate key at line")


def test_a_yaml_syntax_error_is_one_line_with_line_and_column(capsys, tmp_path):
    path = _write(tmp_path, "dmp:\n  n_basis: 50\n transports: [\n")
    err = _refused(capsys, tmp_path, ["plan", str(path)], str(path.resolve()), "not valid YAML")
    assert re.search(r"line \d+, column \d+", err), err
    _refused(capsys, tmp_path, ["plan", str(DATA / "not_yaml.yaml")], "not_yaml.yaml",
             "line 9, column 1: not valid YAML")


def test_exponent_numbers_load_as_numbers_and_special_floats_still_parse(tmp_path):
    path = _write(tmp_path, _default_text().replace("duration_limit_s: 60.0", "duration_limit_s: 1e2")
                  + (
        "velocity_scaling:\n  deadband_N: 4e-3\n  force_limit_N: 3E2\n"
        "  sigma_rate_limit_per_s: .inf\n  paper_exact_simulation_only: true\n"
        "human:\n  pace: 1.0e0\n"
        "wrench_compensation:\n  bias: [-2E-3, 0, 0, 0, 0, 1e-1]\n"))
    s = load_scenario(path)
    vs = s.velocity_scaling
    assert vs.deadband_N == pytest.approx(4e-3) and vs.force_limit_N == 300.0
    assert vs.sigma_rate_limit_per_s == math.inf
    assert s.simulation.duration_limit_s == 100.0
    assert s.wrench_compensation.bias[0] == pytest.approx(-2e-3)
    assert s.wrench_compensation.bias[5] == pytest.approx(0.1)
    assert s.human.pace == 1.0
    # .nan parses as the special float and is then refused by the field's check
    nan = _write(tmp_path, _default_text() + "human:\n  pace: .nan\n", "nan.yaml")
    with pytest.raises(ScenarioError, match=r"human.pace: expected a number, got NaN"):
        load_scenario(nan)
    # a quoted number stays a string, and an integer field refuses a float
    quoted = _write(tmp_path, _default_text() + "human:\n  pace: '4e-3'\n", "quoted.yaml")
    with pytest.raises(ScenarioError, match=r"human.pace: expected a number, got '4e-3'"):
        load_scenario(quoted)
    integer = _write(tmp_path, _default_text().replace("n_basis: 50", "n_basis: 5e1"), "i.yaml")
    with pytest.raises(ScenarioError, match=r"dmp.n_basis: expected an integer, got 50.0"):
        load_scenario(integer)


def test_source_is_not_a_yaml_key(capsys, tmp_path):
    path = _write(tmp_path, _default_text() + "source: /elsewhere/scenario.yaml\n")
    _refused(capsys, tmp_path, ["plan", str(path)], str(path.resolve()), "unknown key 'source'",
             "set by load_scenario")
    assert load_scenario(DEFAULT_SCENARIO).source == str(DEFAULT_SCENARIO.resolve())


def test_an_unknown_key_is_one_short_line_naming_file_path_key_and_a_hint(tmp_path, capsys):
    """File, field path, the key, and at most a short hint (the closest field, or the section's
    class): never the list of every allowed key (it used to run to ~460 characters)."""
    path = _write(tmp_path, _default_text() + "human:\n  paec: 1.2\n", "typo.yaml")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value) == f"{path.resolve()}: human: unknown key 'paec' (did you mean 'pace'?)"
    shipped = Path(__file__).parent / "data" / "scenarios" / "unknown_key.yaml"
    with pytest.raises(ScenarioError) as info:
        load_scenario(shipped)
    message = str(info.value)
    assert message == (f"{shipped.resolve()}: <top level>: unknown key 'bogus_key' "
                       "(not a field of Scenario)")
    # The same hint for a --set override of a field that does not exist.
    with pytest.raises(ScenarioError) as info:
        load_scenario(DEFAULT_SCENARIO, overrides=["limits.tcp_sped_m_s=0.1"])
    override = str(info.value)
    assert override.endswith(": --set limits.tcp_sped_m_s=0.1: unknown field 'tcp_sped_m_s' "
                             "in limits (did you mean 'tcp_speed_m_s'?)"), override
    for text, file in ((message, shipped), (override, DEFAULT_SCENARIO)):
        assert len(text) - len(str(file.resolve())) <= 110, text   # besides the file's path
        assert "allowed keys" not in text and "fields are" not in text and "\n" not in text
    assert len(message) <= 160 and len(override) <= 160
    # Through the CLI: the one line of the error.
    _refused(capsys, tmp_path, ["plan", str(path)], "typo.yaml: human: unknown key 'paec'",
             "did you mean 'pace'?")


def test_a_partial_section_keeps_the_scenario_defaults(tmp_path):
    path = _write(tmp_path, _default_text() + "velocity_scaling:\n  slope_per_N: 0.3\n")
    vs = load_scenario(path).velocity_scaling
    assert vs.slope_per_N == 0.3
    assert (vs.sigma_rate_limit_per_s, vs.lowpass_tau_s) == (2.5, 0.05)


# ---- speed limits that defeat the safety margins -------------------------------------------

def test_the_shipped_margins_hold():
    s = load_scenario(DEFAULT_SCENARIO)
    assert s.limits.tcp_speed_cap_m_s >= s.limits.tcp_speed_m_s * (1 + MIN_CAP_MARGIN_FRACTION)
    assert (s.velocity_scaling.sigma_rate_limit_per_s * s.limits.tcp_speed_m_s
            <= s.limits.tcp_acceleration_m_s2 * (1 + 1e-9))


@pytest.mark.parametrize("speed", ["0.25", "0.23"])
def test_a_nominal_speed_too_close_to_the_cap_is_refused(capsys, tmp_path, speed):
    path = _write(tmp_path, _default_text().replace("tcp_speed_m_s: 0.20", f"tcp_speed_m_s: {speed}"))
    _refused(capsys, tmp_path, ["plan", str(path)], str(path.resolve()), "limits.tcp_speed_m_s",
             "within 10 % of the cap", "overshoot", "pushing partner")


def test_the_cap_margin_check_reads_the_module_constant(tmp_path, monkeypatch):
    text = _default_text().replace("tcp_speed_m_s: 0.20", "tcp_speed_m_s: 0.22")
    text = text.replace("tcp_acceleration_m_s2: 0.5", "tcp_acceleration_m_s2: 0.6")
    path = _write(tmp_path, text)
    load_scenario(path)                                    # 0.22 × 1.10 = 0.242 ≤ 0.25
    monkeypatch.setattr(scenario_module, "MIN_CAP_MARGIN_FRACTION", 0.2)
    with pytest.raises(ScenarioError, match=r"limits.tcp_speed_m_s: .*within 20 % of the cap"):
        load_scenario(path)


@pytest.mark.parametrize(("section", "fragment"), [
    ("velocity_scaling:\n  sigma_rate_limit_per_s: .inf\n", "(no slew limit)"),
    ("velocity_scaling:\n  sigma_rate_limit_per_s: 3.0\n", "more than limits.tcp_acceleration"),
    ("velocity_scaling:\n  sigma_rate_limit_per_s: .inf\n  lowpass_tau_s: 0\n", "(no slew limit)"),
])
def test_a_slew_limit_that_defeats_the_acceleration_bound_is_refused(capsys, tmp_path, section,
                                                                     fragment):
    path = _write(tmp_path, _default_text() + section)
    _refused(capsys, tmp_path, ["plan", str(path)], str(path.resolve()),
             "velocity_scaling.sigma_rate_limit_per_s", fragment, "paper_exact_simulation_only")


def test_paper_exact_loads_for_simulation_and_is_refused_on_hardware(capsys, tmp_path):
    assert load_scenario(_write(tmp_path, _default_text() + (
        "velocity_scaling:\n  lowpass_tau_s: 0\n"), "lowpass_off.yaml"))  # alone it is fine
    path = _write(tmp_path, _default_text() + (
        "velocity_scaling:\n  sigma_rate_limit_per_s: .inf\n  lowpass_tau_s: 0\n"
        "  paper_exact_simulation_only: true\n"
        "hardware:\n  lcm_url: \"udpm://239.241.129.92:29999?ttl=0\"\n  connect_timeout_s: 30\n"))
    s = load_scenario(path)
    assert s.velocity_scaling.paper_exact_simulation_only
    sigmoid = ForceProjectionSigmoid.from_params(s.velocity_scaling, period_s=0.01)
    assert sigmoid.params.sigma_rate_limit_per_s == math.inf
    assert not sigmoid.params.paper_exact_simulation_only
    _refused(capsys, tmp_path, ["run", str(path), "--hardware", "--transport", "1", "--quiet"],
             str(path.resolve()), "velocity_scaling.paper_exact_simulation_only", "hardware")


def test_force_scaling_params_round_trip_through_the_sigmoid():
    params = ForceScalingParams(deadband_N=1.0, paper_exact_simulation_only=True)
    sigmoid = ForceProjectionSigmoid.from_params(params)
    assert dataclasses.replace(params, paper_exact_simulation_only=False) == sigmoid.params


# ---- every transport planned before any is simulated or written -----------------------------

@pytest.mark.parametrize("command", ["plan", "run"])
def test_a_bad_third_transport_leaves_out_untouched(capsys, tmp_path, command):
    _refused(capsys, tmp_path, [command, str(DATA / "unreachable_pose.yaml"), "--no-html"]
             if command == "run" else [command, str(DATA / "unreachable_pose.yaml")],
             "unreachable_pose.yaml", "transports[2].place", "out of reach")


def test_a_colliding_start_names_the_field_configuration_and_bodies(capsys, tmp_path):
    err = _refused(capsys, tmp_path, ["plan", str(DATA / "start_in_table.yaml")],
                   "start_in_table.yaml", "transports[0].q_start_deg",
                   "[66.0, -2.0, -17.0, 0.0, -76.0, -66.0]°", "table::top", "penetration")
    assert re.search(r"gripper::\w+ vs table::top", err), err


def test_stream_give_up_time_must_be_shorter_than_the_duration_limit(tmp_path):
    from cowlift_drake.errors import ScenarioError
    from cowlift_drake.paths import DEFAULT_SCENARIO
    from cowlift_drake.scenario import load_scenario

    text = DEFAULT_SCENARIO.read_text().replace(
        "demo: demos/", f"demo: {DEFAULT_SCENARIO.parent}/demos/")
    text = text.replace("  duration_limit_s: 60.0", "  duration_limit_s: 5.0")
    path = tmp_path / "give_up.yaml"
    path.write_text(text + "\nhardware: {stream_give_up_s: 6.0}\n")
    with pytest.raises(ScenarioError, match=r"give_up\.yaml: hardware\.stream_give_up_s"):
        load_scenario(path)
