"""Every way a demonstration CSV can be bad, through ``cowlift dmp``: exit status 2, one line on
stderr naming the file and the line/column/joint, no traceback and nothing written."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from cowlift_drake.cli import main
from cowlift_drake.dmp.demo import (
    CRX25IA_JOINT_LIMITS_RAD,
    MAX_ABS_JOINT_RAD,
    Demo,
    load_demo,
    minimum_jerk_demo,
    save_demo,
    validate_demo,
)
from cowlift_drake.errors import DemoError
from cowlift_drake.paths import DEFAULT_DEMO

ROOT = DEFAULT_DEMO.parents[2]
HEADER = "t_s,joint_1_rad,joint_2_rad,joint_3_rad,joint_4_rad,joint_5_rad,joint_6_rad\n"
ROW = "0.0,0.1,0.2,0.3,0.4,0.5,0.6\n"


def rows(n: int, start: float = 0.0) -> str:
    return "".join(f"{start + 0.01 * k!r},0.1,0.2,0.3,0.4,0.5,{0.6 + 0.001 * k!r}\n"
                   for k in range(n))


def long_demo_with(line_no: int, bad_line: str, n: int = 2000) -> str:
    """A 2000-sample demo whose data line ``line_no`` (1-based file line) is ``bad_line``."""
    lines = (HEADER + rows(n)).splitlines(keepends=True)
    lines[line_no - 1] = bad_line
    return "".join(lines)


def assert_refused(capsys, tmp_path, path, *fragments, argv=()):
    out = tmp_path / "out.npz"
    before = set(tmp_path.iterdir())
    assert main(["dmp", str(path), "--out", str(out), *argv]) == 2
    captured = capsys.readouterr()
    err = captured.err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    assert str(path) in err, err
    for fragment in fragments:
        assert re.search(fragment, err), (fragment, err)
    assert set(tmp_path.iterdir()) == before  # nothing written, no temporary left
    assert captured.out == ""
    return err


BAD_TEXTS = [
    ("empty", "", [r"empty file, expected a header"]),
    ("comment_only", "# nothing\n\n", [r"empty file"]),
    ("header_only", HEADER, [r"0 samples; at least 2"]),
    ("bad_header", "time,joint_1_rad\n0,1\n1,2\n",
     [r"line 1 \(header\): first column must be 't_s'"]),
    ("degrees", HEADER.replace("joint_2_rad", "joint_2_deg") + rows(5),
     [r"line 1 \(header\): column 'joint_2_deg' must be '<joint>_rad'"]),
    ("unknown_joint", HEADER.replace("joint_6_rad", "joint_7_rad") + rows(5),
     [r"column 'joint_7_rad': 'joint_7' is not a joint of the robot"]),
    ("missing_joint", HEADER.replace(",joint_6_rad", "") + "".join(
        r.rsplit(",", 1)[0] + "\n" for r in rows(5).splitlines()),
     [r"missing column\(s\) 'joint_6_rad'"]),
    ("duplicate_column", HEADER.replace("joint_6_rad", "joint_5_rad") + rows(5),
     [r"line 1 \(header\): columns 6 and 7 are both 'joint_5_rad'"]),
    ("ragged_short", HEADER + rows(3) + "0.5,1,2\n", [r"line 5: 3 fields, the header has 7"]),
    ("ragged_long", HEADER + rows(3) + ROW.strip() + ",9\n",
     [r"line 5: 8 fields, the header has 7"]),
    ("non_numeric", HEADER + rows(3) + "0.5,0.1,abc,0.3,0.4,0.5,0.6\n",
     [r"line 5, column 'joint_2_rad': 'abc' is not a number"]),
    ("underscore_number", HEADER + rows(3) + "0.5,0.1,1_0,0.3,0.4,0.5,0.6\n",
     [r"line 5, column 'joint_2_rad': '1_0' is not a number"]),
    ("empty_cell", HEADER + rows(3) + "0.5,0.1,,0.3,0.4,0.5,0.6\n",
     [r"line 5, column 'joint_2_rad': '' is not a number"]),
    ("nan", HEADER + rows(3) + "0.5,0.1,0.2,NaN,0.4,0.5,0.6\n",
     [r"line 5, column 'joint_3_rad': 'NaN' is not finite"]),
    ("inf_time", HEADER + rows(3) + "inf,0.1,0.2,0.3,0.4,0.5,0.6\n",
     [r"line 5, column 't_s': 'inf' is not finite"]),
    ("overflow", HEADER + rows(3) + "0.5,0.1,0.2,0.3,1e400,0.5,0.6\n",
     [r"line 5, column 'joint_4_rad': '1e400' is not finite"]),
    ("stray_quote_long", long_demo_with(1500, '14.98,0.1,"0.2,0.3,0.4,0.5,0.6\n'),
     [r"line 1500: malformed CSV"]),
    ("stray_quote_after", HEADER + rows(3) + '0.5,0.1,"0.2"x,0.3,0.4,0.5,0.6\n',
     [r"line 5: malformed CSV"]),
    ("quote_in_cell", HEADER + rows(3) + '0.5,0.1,0.2",0.3,0.4,0.5,0.6\n',
     [r"line 5, column 'joint_2_rad': '0.2\"' is not a number"]),
    ("duplicated_time", HEADER + rows(3) + rows(1, 0.02), [r"line 5: .*\(duplicated\)"]),
    ("decreasing_time", HEADER + rows(3) + rows(1, 0.005), [r"line 5: .*\(decreasing\)"]),
    ("one_sample", HEADER + ROW, [r"1 samples; at least 2"]),
    ("too_few_for_dmp", HEADER + rows(2), [r"2 samples; --n-basis 50 needs at least 50"]),
    ("tiny_steps", HEADER + "".join(f"{k * 1e-300!r},0.1,0.2,0.3,0.4,0.5,0.6\n" for k in range(60)),
     [r"column 't_s': the demonstration lasts 5.9e-299 s \(lines 2–61\); expected 0.001 s"]),
    ("huge_times", HEADER + "".join(f"{1e300 + k * 1e290!r},0.1,0.2,0.3,0.4,0.5,0.6\n"
                                    for k in range(60)),
     [r"column 't_s': the demonstration lasts 5.9e\+291 s"]),
    ("late_comment", HEADER + rows(2) + "# late\n" + rows(2, 1.0),
     [r"line 4: comment lines must precede the header"]),
    ("huge_angle", HEADER + rows(3) + "0.5,0.1,0.2,1e300,0.4,0.5,0.6\n",
     [r"line 5: joint 'joint_3' is 1e\+300 rad; a joint angle is within"]),
    ("out_of_range_j2", HEADER + rows(3) + "0.5,0.1,3.2,0.3,0.4,0.5,0.6\n",
     [r"line 5: joint 'joint_2' is 3.2 rad \(183.35°\), outside its range "
      r"\[-3.13985, 3.13985\] rad \(\[-179.9°, 179.9°\]\)"]),
    ("out_of_range_j6", HEADER + rows(3) + "0.5,0.1,0.2,0.3,0.4,0.5,-4.0\n",
     [r"line 5: joint 'joint_6' is -4 rad .*\[-225.0°, 225.0°\]"]),
]


@pytest.mark.parametrize(("name", "text", "fragments"), BAD_TEXTS, ids=[b[0] for b in BAD_TEXTS])
def test_bad_demo_csv_is_one_line_exit_2(capsys, tmp_path, name, text, fragments):
    path = tmp_path / f"{name}.csv"
    path.write_text(text, encoding="utf-8")
    assert_refused(capsys, tmp_path, path, *fragments)


@pytest.mark.parametrize(("name", "data", "fragment"), [
    ("binary", b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" + bytes(range(256)), r"line 3: binary data"),
    ("latin1", (HEADER + rows(3)).encode() + "0.5,0.1,0.2,0.3,0.4,0.5,0.6 # é\n".encode("latin-1"),
     r"line 5: cannot read the demonstration: byte 0xe9 is not UTF-8"),
    ("utf16", (HEADER + rows(3)).encode("utf-16"), r"line 1: binary data"),
])
def test_non_text_demo_is_refused(capsys, tmp_path, name, data, fragment):
    path = tmp_path / f"{name}.csv"
    path.write_bytes(data)
    assert_refused(capsys, tmp_path, path, fragment)


def test_missing_file_and_directory(capsys, tmp_path):
    assert_refused(capsys, tmp_path, tmp_path / "nope.csv", "no such demonstration file")
    folder = tmp_path / "folder.csv"
    folder.mkdir()
    assert_refused(capsys, tmp_path, folder, "is a directory, expected a demonstration CSV")


@pytest.mark.parametrize(("argv", "fragment"), [
    (["--n-basis", "1"], r"--n-basis 1: expected an integer from 2 to 1000"),
    (["--n-basis", "0"], r"--n-basis 0: expected an integer from 2 to 1000"),
    (["--n-basis", "100000"], r"--n-basis 100000: expected an integer from 2 to 1000"),
])
def test_n_basis_out_of_range(capsys, tmp_path, argv, fragment):
    out = tmp_path / "out.npz"
    assert main(["dmp", str(DEFAULT_DEMO), "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert re.search(fragment, err) and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_n_basis_above_samples_names_the_file(capsys, tmp_path):
    path = tmp_path / "short.csv"
    path.write_text(HEADER + rows(40), encoding="utf-8")
    assert_refused(capsys, tmp_path, path, r"40 samples; --n-basis 60 needs at least 60",
                   argv=["--n-basis", "60"])


def test_paper_formulation_error_names_the_file(capsys, tmp_path):
    path = tmp_path / "still.csv"  # joints 1-5 do not move: the paper formulation cannot learn them
    path.write_text(HEADER + rows(200), encoding="utf-8")
    assert_refused(capsys, tmp_path, path, r"joint 'joint_1' moves 0 rad",
                   argv=["--formulation", "paper"])


def test_bad_out_path_is_refused_before_fitting(capsys, tmp_path):
    folder = tmp_path / "x.npz"
    folder.mkdir()
    assert main(["dmp", str(DEFAULT_DEMO), "--out", str(folder)]) == 2
    assert "is a directory" in capsys.readouterr().err
    missing = tmp_path / "no" / "dir" / "x.npz"
    assert main(["dmp", str(DEFAULT_DEMO), "--out", str(missing)]) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "no").exists()


def test_other_robot_demo_needs_no_joint_limits(capsys, tmp_path):
    demo = minimum_jerk_demo([0.0, 0.5], [1.0, -0.5], n_samples=200, joint_names=("a", "b"))
    path = tmp_path / "other.csv"
    save_demo(path, demo)
    assert_refused(capsys, tmp_path, path, r"'a' is not a joint of the robot",
                   argv=["--n-basis", "10"])
    out = tmp_path / "other.npz"
    assert main(["dmp", str(path), "--n-basis", "10", "--no-joint-limits", "--out", str(out)]) == 0
    assert out.is_file()


def test_bom_demo_is_accepted(capsys, tmp_path):
    path = tmp_path / "bom.csv"
    path.write_bytes(b"\xef\xbb\xbf" + (HEADER + rows(5)).encode())
    demo = load_demo(path, joint_limits_rad=CRX25IA_JOINT_LIMITS_RAD)
    assert demo.joint_names[0] == "joint_1" and demo.n_samples == 5
    shipped = tmp_path / "shipped_bom.csv"
    shipped.write_bytes(b"\xef\xbb\xbf" + DEFAULT_DEMO.read_bytes())
    assert main(["dmp", str(shipped)]) == 0
    assert "1001 samples, 6 joints" in capsys.readouterr().out
    crlf = tmp_path / "crlf.csv"
    crlf.write_bytes(b"\xef\xbb\xbf" + (HEADER + rows(5)).replace("\n", "\r\n").encode())
    np.testing.assert_array_equal(load_demo(crlf).q, demo.q)


def test_quoted_cells_are_read(tmp_path):
    path = tmp_path / "quoted.csv"
    path.write_text('"t_s","J1_rad"\n"0","0.5"\n"1", "0.25"\n', encoding="utf-8")
    np.testing.assert_array_equal(load_demo(path).q, [[0.5], [0.25]])


def test_shipped_limit_table_equals_the_robot_model():
    urdf = ET.parse(ROOT / "models" / "crx25ia" / "crx25ia.urdf").getroot()
    model = {j.get("name"): (float(j.find("limit").get("lower")),
                             float(j.find("limit").get("upper")))
             for j in urdf.iter("joint") if j.get("type") == "revolute"}
    assert set(model) == set(CRX25IA_JOINT_LIMITS_RAD)
    for name, (lo, hi) in CRX25IA_JOINT_LIMITS_RAD.items():
        assert model[name] == pytest.approx((lo, hi), abs=1e-8), name
    assert math.degrees(CRX25IA_JOINT_LIMITS_RAD["joint_3"][1]) == pytest.approx(270.0)
    # The shipped demo is inside them.
    load_demo(DEFAULT_DEMO, joint_limits_rad=CRX25IA_JOINT_LIMITS_RAD)


def test_joint_limits_by_position_and_in_arrays():
    t = np.linspace(0.0, 1.0, 5)
    q = np.zeros((5, 2))
    q[3, 1] = 1.5
    validate_demo(t, q, joint_limits_rad=[(-2.0, 2.0), (-2.0, 2.0)])
    with pytest.raises(DemoError, match=r"src: sample 3: joint 'j2' is 1.5 rad .* outside"):
        validate_demo(t, q, source="src", joint_limits_rad=[(-2.0, 2.0), (-1.0, 1.0)])
    with pytest.raises(DemoError, match=r"src: 2 joint columns, the robot has 3 joints"):
        validate_demo(t, q, source="src", joint_limits_rad=[(-2.0, 2.0)] * 3)
    q[2, 0] = MAX_ABS_JOINT_RAD * 1.01
    with pytest.raises(DemoError, match=r"sample 2: joint 'j1' is 12.69\d* rad; a joint angle"):
        Demo(t_s=t, q=q)  # a Demo is never a non-angle, even without a robot


def test_planner_refuses_a_demo_outside_the_robot_ranges(tmp_path):
    from cowlift_drake.paths import DEFAULT_SCENARIO
    from cowlift_drake.planning.transport import TransportPlanner
    from cowlift_drake.scenario import load_scenario

    demo = load_demo(DEFAULT_DEMO)
    q = demo.q.copy()
    q[100, 3] = math.radians(191.0)  # J4 ±190°
    with pytest.raises(DemoError, match=r"demo: sample 100: joint 'joint_4' is 3.33358 rad "
                                        r"\(191.00°\), outside its range"):
        TransportPlanner(load_scenario(DEFAULT_SCENARIO), demo=Demo(demo.t_s, q, demo.joint_names))


def test_scenario_demo_outside_the_robot_ranges_is_refused_by_plan(capsys, tmp_path):
    from cowlift_drake.paths import DEFAULT_SCENARIO

    demo = load_demo(DEFAULT_DEMO)
    q = demo.q.copy()
    q[10:20, 2] = math.radians(-271.0)  # J3 ±270°
    save_demo(tmp_path / "demo.csv", Demo(demo.t_s, q, demo.joint_names))
    text = DEFAULT_SCENARIO.read_text(encoding="utf-8")
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(text.replace("demo: demos/cowl_lip_demo.csv", "demo: demo.csv"),
                        encoding="utf-8")
    out = tmp_path / "plan"
    assert main(["plan", str(scenario), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert f"{tmp_path / 'demo.csv'}: line 13: joint 'joint_3' is -4.72984 rad" in err
    assert not out.exists()


def test_record_demo_output_is_read_by_dmp_with_the_robot_ranges(capsys, tmp_path):
    """``record-demo`` writes with :func:`save_demo` and the plant's joint names: its files pass
    the CRX-25iA check of ``cowlift dmp`` unchanged; an --out folder is refused before recording."""
    from cowlift_drake.paths import DEFAULT_SCENARIO

    demo = load_demo(DEFAULT_DEMO)
    path = tmp_path / "recorded.csv"
    save_demo(path, Demo(demo.t_s + 1.7e9, demo.q, demo.joint_names))  # a recorder's clock
    again = load_demo(path, joint_limits_rad=CRX25IA_JOINT_LIMITS_RAD)
    np.testing.assert_array_equal(again.t_s, demo.t_s + 1.7e9)
    assert main(["dmp", str(path)]) == 0
    capsys.readouterr()
    folder = tmp_path / "folder"
    folder.mkdir()
    assert main(["record-demo", str(DEFAULT_SCENARIO), "--out", str(folder), "--wait", "0.1"]) == 2
    err = capsys.readouterr().err
    assert f"--out {folder}: is a directory" in err and len(err.strip().splitlines()) == 1
