"""The session file, the mode order per participant and the questionnaire typed at the terminal
(in-process, no LSL)."""

from __future__ import annotations

import io
import json

import pytest

from cowlift_drake.lab.protocol import SessionError, load_protocol
from cowlift_drake.lab.questionnaire_entry import ask_mode_questionnaire, ask_ranking
from cowlift_drake.lab.session import Session, Terminal, draw_order, protocol_steps
from cowlift_drake.modes import MODE_NAMES
from cowlift_drake.paths import DEFAULT_SCENARIO


def _write(tmp_path, **fields):
    path = tmp_path / "s.yaml"
    path.write_text(json.dumps({"scenario": str(DEFAULT_SCENARIO), **fields}))
    return path


def test_defaults_and_paths(tmp_path):
    p = load_protocol(_write(tmp_path))
    assert p.modes == MODE_NAMES and p.transports_per_mode == 3 and p.rest_s == 120.0
    assert p.out == tmp_path / "sessions" and p.lsl.marker_stream == "cowlift-markers"
    assert load_protocol(_write(tmp_path), out=tmp_path / "x").out == tmp_path / "x"


@pytest.mark.parametrize(("fields", "fragment"), [
    ({"modes": ["dmp", "jump"]}, "modes: 'jump' is not one of"),
    ({"modes": ["dmp", "dmp"]}, "modes: a mode is listed twice"),
    ({"rest_s": -1}, "rest_s: expected a duration > 0 s"),
    ({"rest_s": "long"}, "rest_s: expected a number"),
    ({"transports_per_mode": 0}, "transports_per_mode: expected ≥ 1"),
    ({"questionnaire": "paper"}, "questionnaire: expected 'terminal' or 'template'"),
    ({"lsl": {"marker": "x"}}, "lsl.marker: unknown field"),
    ({"simulate": {"eeg_rate_hz": 0}}, "simulate.eeg_rate_hz: expected a rate > 0 Hz"),
    ({"confirm": "yes"}, "confirm: expected true or false"),
    ({"colour": 1}, "colour: unknown field"),
    ({"scenario": "missing.yaml"}, "scenario: file"),
])
def test_bad_session_files_are_one_line_naming_file_and_field(tmp_path, fields, fragment):
    path = _write(tmp_path, **fields)
    with pytest.raises(SessionError) as info:
        load_protocol(path)
    assert str(path) in str(info.value) and fragment in str(info.value)
    assert "\n" not in str(info.value)


def test_mode_order_is_seeded_per_participant(tmp_path):
    p = load_protocol(_write(tmp_path, seed=11))
    orders = {pid: draw_order(p, pid) for pid in ("P01", "P02", "P03", "P04", "P05")}
    assert all(sorted(o) == sorted(MODE_NAMES) for o in orders.values())
    assert orders["P01"] == draw_order(p, "P01")
    assert len({tuple(o) for o in orders.values()}) > 1
    steps = [s.id for s in protocol_steps(p, orders["P01"])]
    assert steps[:3] == ["rest", "teaching", f"{orders['P01'][0]}_t1"]
    assert steps[-1] == "ranking" and len(steps) == 2 + 4 * 4 + 1


def test_participant_id_and_repeat_are_checked(tmp_path):
    p = load_protocol(_write(tmp_path))
    with pytest.raises(SessionError, match="--participant"):
        Session(p, "../P1")
    s = Session(p, "P1", terminal=Terminal(io.StringIO(""), io.StringIO()))
    with pytest.raises(SessionError, match="not a step"):
        s.run(repeat="lunch", reason="x")
    with pytest.raises(SessionError, match="give the reason"):
        s.run(repeat="rest", reason=" ")
    with pytest.raises(SessionError, match="not complete yet"):
        s.run(repeat="rest", reason="noise")
    # the order was written before anything else
    state = json.loads((p.out / "P1" / "session.json").read_text())
    assert state["order"] == draw_order(p, "P1") and state["runs"] == []


def test_questionnaire_refuses_out_of_range_answers_as_typed():
    typed = io.StringIO("\n".join(["8", "0", "4.5", "seven", "6"] + ["3"] * 12
                                  + ["very fast", "Fast"]) + "\n")
    said = []
    term = Terminal(typed, io.StringIO())
    rows = ask_mode_questionnaire("P1", "DMP_V", term.ask, said.append)
    assert rows[0] == ("P1", "DMP_V", "fluency_together", "6")
    assert rows[-1] == ("P1", "DMP_V", "velocity_adequate", "Fast")
    assert len(rows) == 14 and all(r[3] == "3" for r in rows[1:13])
    assert [s.split(" is ")[0] for s in said] == [
        "  refused: item fluency_together = '8'", "  refused: item fluency_together = '0'",
        "  refused: item fluency_together = '4.5'", "  refused: item fluency_together = 'seven'",
        "  refused: item velocity_adequate = 'very fast'"]


def test_ranking_must_be_a_permutation():
    typed = io.StringIO("1\n1\n2\n3\n" "2\n1\n4\n3\n")
    said = []
    rows = ask_ranking("P1", ["DMP", "BiTRRT", "DMP_V", "BiTRRT_V"],
                       Terminal(typed, io.StringIO()).ask, said.append)
    assert [r[3] for r in rows] == ["2", "1", "4", "3"]
    assert len(said) == 1 and "not 1…4 once each" in said[0]


def test_end_of_input_is_an_error():
    with pytest.raises(SessionError, match="input ended"):
        ask_mode_questionnaire("P1", "DMP", Terminal(io.StringIO("5\n"), io.StringIO()).ask,
                               print)


def test_a_changed_session_file_is_refused_on_resume(tmp_path):
    p = load_protocol(_write(tmp_path, modes=["dmp"]))
    term = Terminal(io.StringIO(""), io.StringIO())
    with pytest.raises(SessionError, match="not complete yet"):
        Session(p, "P2", terminal=term).run(repeat="rest", reason="x")   # state written
    changed = load_protocol(_write(tmp_path, modes=["dmp"], transports_per_mode=2))
    with pytest.raises(SessionError, match="the session file changed"):
        Session(changed, "P2", terminal=term).run()
