"""Tests of cowlift_drake.dmp.demo: the CSV format, loader, writer, validator and synthetic demos."""

from __future__ import annotations

import numpy as np
import pytest

from cowlift_drake.dmp.demo import (
    Demo,
    load_demo,
    minimum_jerk,
    minimum_jerk_demo,
    save_demo,
    validate_demo,
)
from cowlift_drake.errors import CowliftError, DemoError

HEADER = "t_s,J1_rad,J2_rad\n"


def write(tmp_path, text: str, name: str = "demo.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.001, 0.01, 300)) + 17.25  # uneven, recorder clock
    q = rng.normal(size=(300, 6))
    demo = Demo(t_s=t, q=q, joint_names=("J1", "J2", "J3", "J4", "J5", "J6"))
    path = tmp_path / "out.csv"
    save_demo(path, demo)
    assert [p.name for p in tmp_path.iterdir()] == ["out.csv"]  # atomic: no temporary left
    text = path.read_text()
    assert text.startswith("#")
    assert text.splitlines()[1] == "t_s,J1_rad,J2_rad,J3_rad,J4_rad,J5_rad,J6_rad"
    again = load_demo(path)
    np.testing.assert_array_equal(again.t_s, t)
    np.testing.assert_array_equal(again.q, q)
    assert again.joint_names == demo.joint_names
    assert again.n_samples == 300 and again.n_joints == 6
    assert again.duration_s == pytest.approx(t[-1] - t[0])
    save_demo(path, minimum_jerk_demo([0.0], [1.0], n_samples=50))  # overwrite in place
    assert load_demo(path).n_joints == 1


def test_loader_accepts_comments_blank_lines_and_spaces(tmp_path):
    path = write(
        tmp_path,
        "# recorded by hand\n#units: s, rad\n\n" + HEADER + "0.0, 0.1, 0.2\n\n0.5,0.3 ,0.4\n",
    )
    demo = load_demo(path)
    np.testing.assert_array_equal(demo.t_s, [0.0, 0.5])
    np.testing.assert_array_equal(demo.q, [[0.1, 0.2], [0.3, 0.4]])
    assert demo.joint_names == ("J1", "J2")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", r"empty file, expected a header"),
        ("# only a comment\n", r"empty file"),
        ("time,J1_rad\n0,1\n1,2\n", r"line 1 \(header\): first column must be 't_s', got 'time'"),
        ("t_s,J1_deg\n0,1\n1,2\n", r"column 'J1_deg' must be '<joint>_rad'"),
        ("t_s,_rad\n0,1\n1,2\n", r"column '_rad' must be '<joint>_rad'"),
        ("t_s\n0\n1\n", r"no joint columns"),
        ("t_s,a b_rad\n0,1\n1,2\n", r"joint 0 name 'a b' must be non-empty"),
        ("t_s,J1_rad,J1_rad\n0,1,1\n1,2,2\n",
         r"line 1 \(header\): columns 2 and 3 are both 'J1_rad'"),
        (HEADER + "0,1,2\n0.1,1\n", r"line 3: 2 fields, the header has 3"),
        (HEADER + "0,1,2\n0.1,1,abc\n", r"line 3, column 'J2_rad': 'abc' is not a number"),
        (HEADER + "0,1,2\n0.1,nan,2\n", r"line 3, column 'J1_rad': 'nan' is not finite"),
        (HEADER + "0,1,2\n0.1,1,-inf\n", r"line 3, column 'J2_rad': '-inf' is not finite"),
        (HEADER + "0,1,2\n# late\n0.1,1,2\n", r"line 3: comment lines must precede the header"),
        (HEADER + "0,1,2\n", r"1 samples; at least 2 are needed"),
        (HEADER + "0,1,2\n\n0.2,1,2\n0.2,1,2\n", r"line 5: .*\(duplicated\).* at line 4"),
        (HEADER + "0,1,2\n0.2,1,2\n0.1,1,2\n", r"line 4: .*\(decreasing\)"),
    ],
)
def test_loader_errors_name_file_and_line(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(DemoError, match=message) as info:
        load_demo(path)
    assert str(path) in str(info.value)


def test_loader_missing_and_unreadable(tmp_path):
    with pytest.raises(DemoError, match="no such demonstration file"):
        load_demo(tmp_path / "nope.csv")
    bad = tmp_path / "latin.csv"
    bad.write_bytes(b"t_s,J\xe9_rad\n0,1\n1,2\n")
    with pytest.raises(DemoError, match="cannot read the demonstration"):
        load_demo(bad)


def test_validate_demo_messages():
    t = np.linspace(0.0, 1.0, 10)
    q = np.zeros((10, 2))
    validate_demo(t, q)  # fine
    validate_demo(t, q, ["a", "b"], min_samples=10)
    with pytest.raises(DemoError, match="src: the demo has 10 samples; at least 11"):
        validate_demo(t, q, source="src", min_samples=11)
    q_bad = q.copy()
    q_bad[4, 1] = np.nan
    with pytest.raises(DemoError, match=r"sample 4: joint 'b' is nan"):
        validate_demo(t, q_bad, ["a", "b"])
    t_bad = t.copy()
    t_bad[6] = t_bad[5]
    with pytest.raises(DemoError, match=r"sample 6: .*\(duplicated\).* at sample 5"):
        validate_demo(t_bad, q)
    with pytest.raises(DemoError, match="10 time stamps but 9 joint samples"):
        validate_demo(t, q[:-1])
    with pytest.raises(DemoError, match="1-D array of time stamps"):
        validate_demo(t[:, None], q)
    with pytest.raises(DemoError, match="no joint columns"):
        validate_demo(t, np.zeros((10, 0)))
    with pytest.raises(DemoError, match="must be numbers"):
        validate_demo(["a"] * 10, q)
    with pytest.raises(DemoError, match="3 joint names for 2 joint columns"):
        validate_demo(t, q, ["a", "b", "c"])
    assert issubclass(DemoError, CowliftError) and issubclass(DemoError, ValueError)


def test_demo_is_validated_and_immutable():
    demo = Demo(t_s=[0.0, 1.0, 2.0], q=[[0.0], [1.0], [2.0]])
    assert demo.joint_names == ("j1",)
    with pytest.raises(ValueError, match="read-only"):
        demo.q[0, 0] = 5.0
    with pytest.raises(DemoError, match=r"sample 2: .*decreasing"):
        Demo(t_s=[0.0, 1.0, 0.5], q=[[0.0], [1.0], [2.0]])
    with pytest.raises(DemoError, match="save_demo expects a Demo"):
        save_demo("x.csv", {"t_s": [0, 1]})


def test_minimum_jerk_demo_starts_and_ends_at_rest():
    demo = minimum_jerk_demo([0.1, -0.2], [0.5, -0.2], duration_s=4.0, n_samples=401,
                             bump_rad=[0.3, -0.1])  # fmt: skip
    np.testing.assert_array_equal(demo.q[0], [0.1, -0.2])
    np.testing.assert_allclose(demo.q[-1], [0.5, -0.2], atol=1e-15)
    velocity = np.gradient(demo.q, demo.t_s, axis=0)
    assert np.max(np.abs(velocity[[0, -1]])) < 1e-3
    assert demo.q[:, 1].min() == pytest.approx(-0.3, abs=1e-3)  # the bump on the still joint
    assert minimum_jerk(0.0) == 0.0 and minimum_jerk(1.0) == 1.0
    assert minimum_jerk(0.5) == pytest.approx(0.5)
    with pytest.raises(DemoError, match="must lie inside the motion"):
        minimum_jerk_demo([0.0], [1.0], bump_center=0.1, bump_half_width=0.2)
    with pytest.raises(DemoError, match="q_start has 2 joints but q_goal has 1"):
        minimum_jerk_demo([0.0, 1.0], [1.0])
