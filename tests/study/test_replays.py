"""Issue 26: the study's report links one replay per mode (``cowlift study --replays``): the
first completed run of each mode simulated again with Meshcat — the same run (the stored
duration, checked inside), written as a dressed replay.html and linked from report.md."""

import shutil

from cowlift_drake.study.replays import SECTION, write_mode_replays

from .conftest import MINI


def test_report_links_one_replay_per_mode(mini_a, tmp_path):
    out = tmp_path / "study"
    shutil.copytree(mini_a[0], out)
    report = out / "report.md"   # a section of an earlier call is replaced, not repeated
    report.write_text(report.read_text(encoding="utf-8") + f"\n{SECTION}\n\n- stale link\n",
                      encoding="utf-8")
    replays = write_mode_replays(MINI, out)
    assert set(replays) == {"dmp", "bitrrt_v"}
    text = report.read_text(encoding="utf-8")
    assert text.count(SECTION) == 1 and "stale link" not in text
    assert text.index("## Runs that did not finish") < text.index(SECTION)
    for mode, info in replays.items():
        html = out / info["link"]
        assert html.is_file() and 1e5 < html.stat().st_size < 8e6
        assert "cowlift-sigma" in html.read_text(encoding="utf-8")   # the dressed replay's σ
        assert f"]({info['link']})" in text
        assert info["run_id"].endswith(f"__{mode}__r0")
