"""``cowlift study ... --replays``: one Meshcat replay per mode, linked from the study's report.

For each mode of the study, the first completed run (by run id) is simulated again with its own
user, transport and seeds — the study's runs are deterministic, so it is the same run (its
duration is checked against the stored one) — this time recording Meshcat, and written as
``replays/<mode>/replay.html`` with its figures (:func:`cowlift_drake.outputs.run_report.write_run_outputs`:
the framed camera, the partner's hand and force, the paths, σ). ``report.md`` gets a section
*Replays* linking them (rewritten if present).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from cowlift_drake.errors import CowliftError
from cowlift_drake.execution import run_transport
from cowlift_drake.fileio import write_text_atomic
from cowlift_drake.modes import mode_label, parse_mode
from cowlift_drake.outputs.run_report import write_run_outputs
from cowlift_drake.study.analysis import collect_records
from cowlift_drake.study.config import load_study
from cowlift_drake.study.runner import OK, build_planner
from cowlift_drake.study.users import make_user

SECTION = "## Replays"
DURATION_TOLERANCE_S = 1e-6


def _transport_index(scenario, name: str) -> int:
    for i, t in enumerate(scenario.transports):
        if (t.name or f"transport_{i + 1}") == name:
            return i
    raise CowliftError(f"no transport named {name!r}")


def _link_section(replays: dict[str, dict]) -> str:
    lines = [SECTION, "", "One replay per mode (Meshcat, self-contained HTML; open it in a "
             "browser): the first completed run of the mode, simulated again.", ""]
    for mode, info in replays.items():
        lines.append(f"- {mode_label(mode)}: [{info['run_id']}]({info['link']}) "
                     f"({info['duration_s']:.2f} s)")
    return "\n".join(lines) + "\n"


def _with_section(report: str, section: str) -> str:
    if SECTION in report:
        head, _, tail = report.partition(SECTION)
        rest = tail.split("\n## ", 1)
        tail = ("\n## " + rest[1]) if len(rest) > 1 else ""
        return head + section + tail
    return report.rstrip("\n") + "\n\n" + section


def write_mode_replays(study_path: str | Path, out_dir: str | Path, *,
                       scenario_overrides: list[str] | None = None,
                       progress: Callable[[str], None] | None = None) -> dict[str, dict]:
    """Write ``replays/<mode>/`` for every mode with a completed run in ``out_dir`` and link
    them from ``report.md`` (module docstring); returns ``{mode: {run_id, link, duration_s}}``.

    Raises:
        CowliftError: no completed run in ``out_dir``, or a replayed run that does not repeat
            the stored one (another duration: the study folder is not this study's).
    """
    from pydrake.geometry import Meshcat


    say = progress or (lambda _text: None)
    out_dir = Path(out_dir)
    study, scenario = load_study(study_path, overrides=scenario_overrides)
    records = sorted((r for r in collect_records(study, scenario, out_dir)
                      if r.get("status") == OK), key=lambda r: r["run_id"])
    if not records:
        raise CowliftError(f"{out_dir}: no completed run of the study to replay")
    planners: dict[str, object] = {}
    done: dict[str, dict] = {}
    for mode in study.modes:
        rec = next((r for r in records if r["mode"] == mode), None)
        if rec is None:
            continue
        user = make_user(study, study.user(rec["user"]), scenario.human)
        if user.name not in planners:
            planners[user.name] = build_planner(study, scenario, user)[1]
        planner = planners[user.name]
        planner_name, _ = parse_mode(mode)
        index = _transport_index(scenario, rec["transport"])
        planned = (planner.plan(index, "dmp") if planner_name == "dmp" else
                   planner.plan(index, planner_name, seed=rec["seeds"]["bitrrt"]))
        meshcat = Meshcat()   # one per run, as cowlift run: a fresh scene and recording
        say(f"replay {rec['run_id']}")
        run = run_transport(scenario, planned, mode,
                            human=user.human_params(rec["seeds"]["human"]), meshcat=meshcat)
        if abs(run.duration_s - rec["duration_s"]) > DURATION_TOLERANCE_S:
            raise CowliftError(f"{out_dir}: run {rec['run_id']} replayed in {run.duration_s:.3f}"
                               f" s, stored {rec['duration_s']:.3f} s: not this study's results")
        folder = out_dir / "replays" / mode
        write_run_outputs(folder, run, planner, meshcat)
        done[mode] = {"run_id": rec["run_id"], "link": f"replays/{mode}/replay.html",
                      "duration_s": run.duration_s}
    report = out_dir / "report.md"
    text = report.read_text(encoding="utf-8") if report.is_file() else "# Study\n"
    write_text_atomic(report, _with_section(text, _link_section(done)))
    return done
