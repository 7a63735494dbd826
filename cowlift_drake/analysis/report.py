"""Write the analysis outputs: CSV tables, PNG figures and a ``report.md`` per analysis.

Physio (:func:`write_physio_report`) and questionnaire (:func:`write_questionnaire_report`) each
write into one output folder. Both rank tests are always tabulated; ``figure_test`` selects the
one whose stars are drawn and summarised (the paper's choice by default: Mann–Whitney U for the
SCL and the questionnaire, Wilcoxon signed-rank for the θ/α index).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cowlift_drake.analysis import figures
from cowlift_drake.analysis.physio import PhysioResults
from cowlift_drake.analysis.questionnaire import (
    VELOCITY_CATEGORIES,
    Responses,
    ranking_normalized,
    ranking_scores,
    score_tables,
    velocity_histogram,
)
from cowlift_drake.analysis.stats import (
    TESTS,
    PairTest,
    SubjectModeTable,
    pairwise_tests,
    shapiro_per_mode,
)
from cowlift_drake.errors import AnalysisError
from cowlift_drake.fileio import write_csv_atomic, write_text_atomic

#: The paper's test per analysis.
PAPER_TESTS = {"scl": "mannwhitney", "index": "wilcoxon", "questionnaire": "mannwhitney"}
TEST_NAMES = {"mannwhitney": "Mann–Whitney U (independent groups)",
              "wilcoxon": "Wilcoxon signed-rank (paired within subject)"}


def _fmt(x: float, digits: int = 4) -> str:
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}g}"


def _num(x: float | None) -> str:
    """A CSV cell with every digit: ``repr`` of the float (shortest round-trip form; a Unix time
    1.7e9 s keeps its µs), empty for NaN/None. The rounded :func:`_fmt` is only for report.md."""
    if x is None:
        return ""
    x = float(x)
    return "" if math.isnan(x) else repr(x)


def _write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[object]]) -> Path:
    write_csv_atomic(path, header, rows, lineterminator="\n", encoding="utf-8", cell=None)
    return path


def _md_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _stats_block(out: Path, stem: str, table: SubjectModeTable, figure_test: str
                 ) -> tuple[dict[str, list[PairTest]], list[str]]:
    """Normality + both tests of one normalised table → CSVs; returns tests and markdown lines."""
    normality = shapiro_per_mode(table)
    _write_csv(out / f"{stem}_normality.csv", ["mode", "n", "W", "p_value", "normal_at_0.05"],
               [[n.mode, n.n, _num(n.statistic), _num(n.p_value),
                 "" if math.isnan(n.p_value) else n.normal] for n in normality])
    tests = {t: pairwise_tests(table, t) for t in TESTS}
    _write_csv(out / f"{stem}_tests.csv",
               ["mode_a", "mode_b", "test", "n_a", "n_b", "statistic", "p_value", "stars"],
               [[r.mode_a, r.mode_b, r.test, r.n_a, r.n_b, _num(r.statistic), _num(r.p_value),
                 r.stars] for t in TESTS for r in tests[t]])
    md = [f"Shapiro–Wilk per mode (`{stem}_normality.csv`):", "",
          _md_table(["mode", "n", "W", "p"],
                    [[n.mode, n.n, _fmt(n.statistic, 3), _fmt(n.p_value, 3)] for n in normality]),
          "", f"Pairwise tests (`{stem}_tests.csv`; stars drawn for {TEST_NAMES[figure_test]}):",
          "", _md_table(["pair", "Mann–Whitney p", "Wilcoxon p", "stars (figure)"],
                        [[f"{a.mode_a} vs {a.mode_b}", _fmt(a.p_value, 3), _fmt(w.p_value, 3),
                          (a if figure_test == "mannwhitney" else w).stars or "n.s."]
                         for a, w in zip(tests["mannwhitney"], tests["wilcoxon"], strict=True)]),
          ""]
    return tests, md


def _summary_rows(table: SubjectModeTable, fmt=_fmt) -> list[list[object]]:
    rows = []
    for mode in table.modes:
        col = table.column(mode)
        col = col[np.isfinite(col)]
        rows.append([mode, col.size,
                     fmt(float(np.mean(col))) if col.size else "",
                     fmt(float(np.std(col, ddof=1))) if col.size > 1 else "",
                     fmt(float(np.median(col))) if col.size else ""])
    return rows


def write_physio_report(results: PhysioResults, out: Path | str, test: str = "paper",
                        example_subject: str | None = None) -> Path:
    """Write the physio tables, figures and ``report.md`` into ``out``; returns the report path."""
    out = Path(out)
    if example_subject is not None and results.cleaned_eda \
            and example_subject not in results.cleaned_eda:
        # Checked before anything is written, so a bad option leaves no half-written folder.
        raise AnalysisError(
            f"--example-subject {example_subject}: no such subject "
            f"(subjects: {', '.join(sorted(results.cleaned_eda))})"
        )
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for r in results.phases:
        ta = r.theta_alpha
        rows.append([r.phase.subject, r.phase.mode, r.phase.trial, _num(r.phase.start_s),
                     _num(r.phase.end_s), _num(r.scl_uS),
                     *([_num(ta.theta_f3), _num(ta.theta_f4), _num(ta.alpha_p3),
                        _num(ta.alpha_p4), _num(ta.index)] if ta else [""] * 5)])
    _write_csv(out / "physio_phases.csv",
               ["subject", "mode", "trial", "start_s", "end_s", "scl_uS", "theta_f3_uV2",
                "theta_f4_uV2", "alpha_p3_uV2", "alpha_p4_uV2", "theta_alpha_index"], rows)
    cfg = results.config
    md = ["# Physiological indexes", "",
          f"Subjects: {len({r.phase.subject for r in results.phases})}; phases: "
          f"{len(results.phases)} (per-phase values in `physio_phases.csv`).", "",
          "Method: EDA low-pass Butterworth order 4 at "
          f"{cfg.eda_lowpass_hz:g} Hz (zero phase) + boxcar/Parzen smoothing of "
          f"{cfg.eda_smoothing_s:g} s; SCL = mean over each phase. EEG band-pass 0.5–40 Hz and "
          f"band-stop 49–51 Hz (Butterworth N = 2, zero phase); Welch PSD with {cfg.welch_window_s:g}"
          f" s Hann windows and {cfg.welch_overlap:.0%} overlap; θ = 4–8 Hz at "
          f"{cfg.eeg_channels[0]}/{cfg.eeg_channels[1]}, α = 8–13 Hz at "
          f"{cfg.eeg_channels[2]}/{cfg.eeg_channels[3]}; index = mean of θ_F3/α_P3 and θ_F4/α_P4."
          " Trials are averaged per subject and mode, then min-max normalised per subject.", ""]
    metrics = []
    if "eda" in cfg.signals:
        metrics.append(("scl", "scl", "normalized SCL"))
    if "eeg" in cfg.signals:
        metrics.append(("index", "theta_alpha", "normalized θ/α index"))
    for metric, stem, label in metrics:
        raw = results.per_subject_mode(metric)
        norm = raw.normalized_per_subject()
        _write_csv(out / f"{stem}_per_subject.csv",
                   ["subject", "mode", "value", "normalized", "rest_value"],
                   [[s, m, _num(raw.values[i, j]), _num(norm.values[i, j]),
                     _num(results.rest_value(s, metric))]
                    for i, s in enumerate(raw.subjects) for j, m in enumerate(raw.modes)])
        figure_test = PAPER_TESTS[metric] if test == "paper" else test
        tests, block = _stats_block(out, stem, norm, figure_test)
        png = figures.plot_boxplot(norm, tests[figure_test],
                                   out / f"{stem}_boxplot.png", label)
        md += [f"## {raw.name}", "",
               f"Per subject and mode: `{stem}_per_subject.csv` (raw, normalised, rest baseline).",
               "", _md_table(["mode", "n", "mean (normalized)", "std", "median"],
                             _summary_rows(norm)), "", *block, f"![{label}]({png.name})", ""]
    if "eda" in cfg.signals and results.cleaned_eda:
        subject = example_subject or sorted(results.cleaned_eda)[0]
        t, raw_x, clean_x = results.cleaned_eda[subject]
        phases = [r.phase for r in results.phases if r.phase.subject == subject]
        png = figures.plot_eda_timeseries(t, raw_x, clean_x, phases, subject,
                                          out / "eda_timeseries.png")
        md += ["## EDA time series", "", f"![EDA of subject {subject}]({png.name})", ""]
    md += _scalp_section(results, out, example_subject)
    if results.notes:
        md += ["## Left out and cut", "",
               "What the recordings' loading left out (e.g. a phase interrupted when the "
               "session was killed and resumed) or cut (a gap in a stream):", "",
               *(f"- {note}" for note in results.notes), ""]
    report = out / "report.md"
    write_text_atomic(report, "\n".join(md), encoding="utf-8")
    return report


def _scalp_section(results: PhysioResults, out: Path, subject: str | None) -> list[str]:
    """The paper's head figure: θ and α over the scalp during two transports of one subject
    (its first DMP and first BiTRRT trial; else its first two transports). No EEG, no section."""
    with_bands = [r for r in results.phases if r.band_powers and not r.phase.is_rest]
    if subject is None:
        subjects = sorted({r.phase.subject for r in with_bands})
        if not subjects:
            return []
        subject = subjects[0]
    mine = sorted((r for r in with_bands if r.phase.subject == subject),
                  key=lambda r: r.phase.start_s)
    chosen = [next((r for r in mine if r.phase.mode == mode), None) for mode in ("DMP", "BiTRRT")]
    chosen = [r for r in chosen if r is not None]
    if len(chosen) < 2:
        chosen = mine[:2]
    if not chosen:
        return []
    png = figures.plot_scalp_maps(
        [(f"{r.phase.mode}, trial {r.phase.trial}", r.band_powers) for r in chosen],
        out / "eeg_scalp_maps.png")
    rows = [[f"{r.phase.mode} {r.phase.trial}", name, _fmt(p["theta"], 5), _fmt(p["alpha"], 5)]
            for r in chosen for name, p in r.band_powers.items()]
    return ["## EEG band power over the scalp", "",
            f"Subject {subject}: θ (4–8 Hz) and α (8–13 Hz) power at each electrode during "
            "two transports, as in the paper's head figure (map between electrodes: "
            "inverse-distance weighting, `cowlift_drake.analysis.signals.scalp`).", "",
            _md_table(["transport", "electrode", "θ [µV²]", "α [µV²]"], rows), "",
            f"![θ and α over the scalp]({png.name})", ""]


def write_questionnaire_report(responses: Responses, out: Path | str, test: str = "paper"
                               ) -> Path:
    """Write the questionnaire tables, figures and ``report.md`` into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tables = score_tables(responses)
    _write_csv(out / "questionnaire_scores.csv", ["subject", "mode", "measure",
                                                  "normalized_score"],
               [[s, m, t.name, _num(t.values[i, j])] for t in tables
                for i, s in enumerate(t.subjects) for j, m in enumerate(t.modes)
                if np.isfinite(t.values[i, j])])
    _write_csv(out / "questionnaire_summary.csv", ["measure", "mode", "n", "mean", "std",
                                                   "median"],
               [[t.name, *row] for t in tables for row in _summary_rows(t, _num)])
    figure_test = PAPER_TESTS["questionnaire"] if test == "paper" else test
    md = ["# Questionnaire", "",
          f"Subjects: {len(responses.subjects)}; modes: {', '.join(responses.modes)}. Scale "
          "scores are the sums of the item scores (reverse-coded items as 8 − r) divided by the "
          "maximum achievable score (7 × number of items); single items r / 7.", ""]
    all_tests: dict[str, list[PairTest]] = {}
    normality_rows, test_rows = [], []
    for t in tables:
        tests = {name: pairwise_tests(t, name) for name in TESTS}
        all_tests[t.name] = tests[figure_test]
        normality_rows += [[t.name, n.mode, n.n, _num(n.statistic), _num(n.p_value)]
                           for n in shapiro_per_mode(t)]
        test_rows += [[t.name, r.mode_a, r.mode_b, r.test, r.n_a, r.n_b, _num(r.statistic),
                       _num(r.p_value), r.stars] for name in TESTS for r in tests[name]]
    _write_csv(out / "questionnaire_normality.csv", ["measure", "mode", "n", "W", "p_value"],
               normality_rows)
    _write_csv(out / "questionnaire_tests.csv", ["measure", "mode_a", "mode_b", "test", "n_a",
                                                 "n_b", "statistic", "p_value", "stars"],
               test_rows)
    png = figures.plot_scores(tables, all_tests, out / "questionnaire_scores.png")
    md += ["## Normalized scores", "",
           _md_table(["measure", *responses.modes],
                     [[t.name, *(_fmt(float(np.nanmean(t.column(m))), 3) for m in t.modes)]
                      for t in tables]), "",
           f"Significant pairs ({TEST_NAMES[figure_test]}; all tests in "
           "`questionnaire_tests.csv`):", ""]
    sig = [[name, f"{r.mode_a} vs {r.mode_b}", _fmt(r.p_value, 3), r.stars]
           for name, rs in all_tests.items() for r in rs if r.stars]
    md += [_md_table(["measure", "pair", "p", "stars"], sig) if sig else "none", "",
           f"![normalized scores]({png.name})", ""]
    if responses.ranking:
        sums, norm = ranking_scores(responses), ranking_normalized(responses)
        _write_csv(out / "ranking.csv", ["mode", "score_sum", "normalized"],
                   [[m, _num(sums[m]), _num(norm[m])] for m in responses.modes])
        png = figures.plot_ranking(norm, out / "ranking.png")
        md += ["## Ranking", "", "Rank position p scored 4 − p (3 = most preferred), summed over "
               "subjects and normalised by 3 × subjects.", "",
               _md_table(["mode", "sum", "normalized"],
                         [[m, _fmt(sums[m]), _fmt(norm[m], 3)] for m in responses.modes]), "",
               f"![ranking]({png.name})", ""]
    hist = velocity_histogram(responses)
    _write_csv(out / "velocity_adequacy.csv", ["mode", *VELOCITY_CATEGORIES],
               [[m, *hist[m].tolist()] for m in responses.modes])
    png = figures.plot_velocity_histogram(hist, VELOCITY_CATEGORIES,
                                          out / "velocity_adequacy.png")
    md += ["## The robot velocity was adequate", "",
           _md_table(["mode", *VELOCITY_CATEGORIES],
                     [[m, *hist[m].tolist()] for m in responses.modes]), "",
           f"![velocity adequacy]({png.name})", ""]
    report = out / "report.md"
    write_text_atomic(report, "\n".join(md), encoding="utf-8")
    return report
