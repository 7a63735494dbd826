"""Driving ``cowlift session`` and ``cowlift record-lsl`` as real processes for the tests."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

from cowlift_drake.paths import DEFAULT_SCENARIO
from tests.lab.lsl_helpers import unique

ROOT = Path(__file__).resolve().parents[2]


def write_protocol(folder: Path, *, modes=("dmp", "dmp_v"), transports=1, confirm=False,
                   wait_s=0.0, rest_s=2.5, questionnaire="terminal") -> tuple[Path, dict]:
    """A short session file with stream names unique to this test; (path, names)."""
    names = {k: unique(f"t-{k}") for k in ("markers", "robot", "eeg", "eda")}
    path = folder / "session.yaml"
    path.write_text(json.dumps({
        "scenario": str(DEFAULT_SCENARIO), "out": "participants", "rest_s": rest_s,
        "modes": list(modes), "transports_per_mode": transports, "confirm": confirm,
        "questionnaire": questionnaire,
        "lsl": {"marker_stream": names["markers"], "robot_stream": names["robot"],
                "wait_for_recorder_s": wait_s},
        "simulate": {"eeg_stream": names["eeg"], "eda_stream": names["eda"]},
    }), encoding="utf-8")
    return path, names


def cli(*args: str, stdin=subprocess.PIPE) -> subprocess.Popen:
    """``python -m cowlift_drake.cli ARGS`` with this checkout on the path."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "cowlift_drake.cli", *args], stdin=stdin,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def answers(n_modes: int, first_bad: str | None = None) -> str:
    """Questionnaire answers for ``n_modes`` modes (13 Likert items and the velocity item
    each); ``first_bad``: an out-of-range answer typed before the first one."""
    one = ["5"] * 13 + ["Adequate"]
    lines = ([first_bad] if first_bad else []) + one * n_modes
    return "\n".join(lines) + "\n"


def drive(proc: subprocess.Popen, on_line) -> list[str]:
    """Read ``proc``'s stdout line by line; ``on_line(line)`` returns text to type, ``None``,
    or ``"KILL"`` (SIGKILL the process and stop). Returns the lines read."""
    seen = []
    for line in proc.stdout:
        seen.append(line.rstrip("\n"))
        reply = on_line(line)
        if reply == "KILL":
            proc.send_signal(signal.SIGKILL)
            break
        if reply is not None:
            proc.stdin.write(reply)
            proc.stdin.flush()
    proc.wait(timeout=120)
    return seen
