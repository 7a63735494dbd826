"""Issue 26, the replay a person wants to watch: ``replay.html`` of a ``cowlift run`` of dmp_v,
rendered in headless Chromium (tests/outputs/replay_shots.py), opens framed on the cell (the robot's and
the part's pixels — those that change when they are hidden — cover a sensible, centred share of
the image), shows the partner's hand, the force arrow and the paths (pixels that change when
``/cowlift`` is hidden), and σ on screen at the replay's time (the log's value)."""

from __future__ import annotations

import csv
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from cowlift_drake.paths import DEFAULT_SCENARIO
from tests.lab.session_helpers import ROOT
from tests.outputs.replay_shots import ROBOT_AND_PART, coverage, dom, screenshot

AT_S = 6.0   # mid-transport: the partner pulls, σ ≈ 0.9


@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    done = subprocess.run([sys.executable, "-m", "cowlift_drake.cli", "run",
                           str(DEFAULT_SCENARIO), "--mode", "dmp_v", "--transport", "1",
                           "--out", str(out), "--quiet"], capture_output=True, text=True,
                          timeout=600, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert done.returncode == 0, done.stderr
    folder = next(out.glob("*_dmp_v"))
    return folder / "replay.html", folder / "log.csv"


@pytest.mark.slow
def test_replay_opens_framed_on_the_cell(replay, tmp_path):
    html, _ = replay
    assert html.stat().st_size < 8e6   # a few MB: the recording and the dressing
    shown = screenshot(html, tmp_path / "shown.png", at_s=AT_S)
    hidden = screenshot(html, tmp_path / "hidden.png", at_s=AT_S, hide=ROBOT_AND_PART)
    share, (r0, r1, c0, c1) = coverage(shown, hidden)
    assert share > 0.02, share                   # the robot is not a speck in the distance
    assert r1 - r0 > 0.4, (r0, r1)               # it spans much of the image's height
    assert 0.02 < r0 and r1 < 0.98 and 0.02 < c0 and c1 < 0.98, (r0, r1, c0, c1)   # not cut
    assert 0.3 < (r0 + r1) / 2 < 0.7 and 0.3 < (c0 + c1) / 2 < 0.7   # and centred
    undressed = screenshot(html, tmp_path / "undressed.png", at_s=AT_S, hide=[["cowlift"]])
    extra, _ = coverage(shown, undressed)
    assert extra > 0.002, extra                  # the hand, the force arrow, the paths


@pytest.mark.slow
def test_sigma_on_screen_is_the_logged_value_at_the_replay_time(replay):
    html, log = replay
    page = dom(html, at_s=AT_S)
    shown = float(re.search(r'id="cowlift-sigma-value">([0-9.]+)<', page).group(1))
    with open(log, newline="") as f:
        rows = list(csv.DictReader(f))
    t = np.array([float(r["t_s"]) for r in rows])
    sigma = np.array([float(r["sigma"]) for r in rows])
    near = sigma[np.abs(t - AT_S) < 0.1]   # the overlay holds 300 samples of the transport
    assert near.min() - 0.01 <= shown <= near.max() + 0.01, (shown, near.min(), near.max())
