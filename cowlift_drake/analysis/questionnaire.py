"""Questionnaire after Hoffman (2019), IEEE THMS 49(3): items, validation and scoring.

Input: a CSV with one row per subject × mode × item, columns ``subject,mode,item,response``
(documented in ``docs/analysis.md``). ``item`` is an item id of :data:`ITEMS` (or its verbatim text).

- Likert items: integer 1–7 (1 = strongly disagree). Reverse-coded items (R) are scored ``8 − r``.
- Velocity item ``velocity_adequate``: one of ``Too slow, Slow, Adequate, Fast, Too fast`` (or 1–5).
- Ranking ``ranking``: the rank position the subject gave the mode, 1 = most preferred … 4 = least;
  scored ``4 − position`` (3 = most preferred, 0 = least) and summed over subjects.

Scale score of a subject and mode: ``Σ_items score / (7 · n_items)`` (normalised by the maximum
achievable score, as in the paper); single items ``r / 7``; the ranking aggregate
``Σ_subjects (4 − position) / (3 · n_subjects)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cowlift_drake.analysis._csv import read_table
from cowlift_drake.analysis.modes import MODES
from cowlift_drake.analysis.stats import SubjectModeTable
from cowlift_drake.errors import AnalysisError

LIKERT_MAX = 7
QUESTIONNAIRE_COLUMNS = ("subject", "mode", "item", "response")


@dataclass(frozen=True)
class Item:
    """A questionnaire item: id, verbatim text, whether it is reverse-coded."""

    id: str
    text: str
    reverse: bool = False


#: Likert items (7-point), in questionnaire order.
ITEMS: tuple[Item, ...] = (
    Item("fluency_together", "The human-robot team worked fluently together."),
    Item("fluency_improved", "The human-robot team's fluency improved over time."),
    Item("fluency_robot", "The robot contributed to the fluency of the interaction."),
    Item("contrib_carry_weight",
         "I had to carry the weight to make the human-robot team better.", reverse=True),
    Item("contrib_equal", "The robot contributed equally to the team performance."),
    Item("contrib_me_most_important",
         "I was the most important team member on the team.", reverse=True),
    Item("contrib_robot_most_important",
         "The robot was the most important team member on the team."),
    Item("trust_right_time", "I trusted the robot to do the right thing at the right time."),
    Item("trustworthy", "The robot was trustworthy."),
    Item("traits_intelligent", "The robot was intelligent."),
    Item("traits_committed", "The robot was committed to the task."),
    Item("cooperative", "The robot was cooperative"),
    Item("predictable", "The robot trajectory was predictable"),
)
ITEM_BY_ID: dict[str, Item] = {item.id: item for item in ITEMS}

#: Scales (Hoffman 2019) → item ids. "The robot was trustworthy." belongs to two scales.
SCALES: dict[str, tuple[str, ...]] = {
    "Human-Robot Fluency": ("fluency_together", "fluency_improved", "fluency_robot"),
    "Robot Relative Contribution": (
        "contrib_carry_weight", "contrib_equal",
        "contrib_me_most_important", "contrib_robot_most_important",
    ),
    "Trust in Robot": ("trust_right_time", "trustworthy"),
    "Positive Teammate Traits": ("traits_intelligent", "trustworthy", "traits_committed"),
}
#: Single items shown beside the scales.
SINGLE_ITEMS: dict[str, str] = {
    "The robot was cooperative": "cooperative",
    "The robot trajectory was predictable": "predictable",
}

VELOCITY_ITEM = Item("velocity_adequate", "The robot velocity was adequate")
VELOCITY_CATEGORIES: tuple[str, ...] = ("Too slow", "Slow", "Adequate", "Fast", "Too fast")
RANKING_ITEM = Item("ranking", "Final ranking of the four modes (1 = most preferred)")


def _key(text: str) -> str:
    return " ".join(text.strip().rstrip(".").replace("’", "'").lower().split())


_ITEM_LOOKUP: dict[str, str] = {}
for _item in (*ITEMS, VELOCITY_ITEM, RANKING_ITEM):
    _ITEM_LOOKUP[_item.id] = _item.id
    _ITEM_LOOKUP[_key(_item.text)] = _item.id
_VELOCITY_LOOKUP = {_key(c): i + 1 for i, c in enumerate(VELOCITY_CATEGORIES)}


@dataclass(frozen=True)
class Responses:
    """Validated answers.

    Attributes:
        subjects: subject ids, sorted.
        modes: the modes present, in :data:`MODES` order.
        likert: ``{(subject, mode, item_id): raw response 1–7}``.
        velocity: ``{(subject, mode): category index 1–5}``.
        ranking: ``{(subject, mode): rank position 1–4}`` (empty when no ranking rows).
    """

    subjects: tuple[str, ...]
    modes: tuple[str, ...]
    likert: dict[tuple[str, str, str], int]
    velocity: dict[tuple[str, str], int]
    ranking: dict[tuple[str, str], int]


def read_questionnaire(paths: Sequence[Path | str]) -> Responses:
    """Read and validate one or more questionnaire CSV files (rows are pooled).

    Raises:
        AnalysisError: missing column, unknown mode or item, response outside its range,
            duplicate (subject, mode, item) row, missing item for a subject and mode, ranking that is
            not a permutation of 1–4. Messages name file, line, subject, mode and item.
    """
    likert: dict[tuple[str, str, str], int] = {}
    velocity: dict[tuple[str, str], int] = {}
    ranking: dict[tuple[str, str], int] = {}
    where_seen: dict[tuple[str, str, str], str] = {}
    for path in (Path(p) for p in paths):
        for row in read_table(path, QUESTIONNAIRE_COLUMNS):
            where = f"{path}, line {row.line}"
            subject, mode, item_text, response = (
                row.get("subject"), row.get("mode"), row.get("item"), row.get("response"))
            if not subject:
                raise AnalysisError(f"{where}: field 'subject' is empty")
            if mode not in MODES:
                raise AnalysisError(
                    f"{where}: subject {subject}: field 'mode' = {mode!r} is not one of "
                    f"{', '.join(MODES)}"
                )
            item_id = _ITEM_LOOKUP.get(_key(item_text))
            if item_id is None:
                raise AnalysisError(
                    f"{where}: subject {subject}, {mode}: unknown item {item_text!r} "
                    f"(see docs/analysis.md for the item ids)"
                )
            key = (subject, mode, item_id)
            if key in where_seen:
                raise AnalysisError(
                    f"{where}: duplicate row for subject {subject}, {mode}, item {item_id} "
                    f"(first at {where_seen[key]})"
                )
            where_seen[key] = where
            prefix = f"{where}: subject {subject}, {mode}, item {item_id}: field 'response'"
            if item_id == VELOCITY_ITEM.id:
                velocity[(subject, mode)] = _parse_velocity(response, prefix)
            elif item_id == RANKING_ITEM.id:
                ranking[(subject, mode)] = _parse_int(response, 1, len(MODES), prefix)
            else:
                likert[key] = _parse_int(response, 1, LIKERT_MAX, prefix)
    if not where_seen:
        raise AnalysisError(f"{', '.join(str(p) for p in paths)}: no answers")
    return _validated(paths, likert, velocity, ranking)


def _parse_int(text: str, lo: int, hi: int, prefix: str) -> int:
    """An integer answer ``lo ≤ r ≤ hi``; ``6`` and ``6.0`` are read, ``6.5``, ``NaN``, ``inf``
    and ``8`` refused with a message naming the field (``prefix``) and the scale."""
    try:
        value = float(text)
    except ValueError:
        raise AnalysisError(
            f"{prefix} = {text!r} is not a number (expected an integer in {lo}–{hi})") from None
    if not math.isfinite(value):
        reason = "not finite"
    elif value != int(value):
        reason = "not a whole number"
    elif not lo <= value <= hi:
        reason = "outside the scale"
    else:
        return int(value)
    raise AnalysisError(f"{prefix} = {text!r} is not an integer in {lo}–{hi} ({reason})")


def parse_likert(text: str, prefix: str) -> int:
    """A Likert answer 1–7 as typed (the file reader's rule); :class:`AnalysisError` naming
    ``prefix`` otherwise."""
    return _parse_int(text, 1, LIKERT_MAX, prefix)


def parse_velocity(text: str, prefix: str) -> int:
    """A velocity answer (a category of :data:`VELOCITY_CATEGORIES` or 1–5) → its index 1–5."""
    return _parse_velocity(text, prefix)


def parse_rank(text: str, n_modes: int, prefix: str) -> int:
    """A rank position 1–``n_modes`` as typed."""
    return _parse_int(text, 1, n_modes, prefix)


def _parse_velocity(text: str, prefix: str) -> int:
    if _key(text) in _VELOCITY_LOOKUP:
        return _VELOCITY_LOOKUP[_key(text)]
    try:
        return _parse_int(text, 1, len(VELOCITY_CATEGORIES), prefix)
    except AnalysisError:
        raise AnalysisError(
            f"{prefix} = {text!r} is not one of {', '.join(VELOCITY_CATEGORIES)} (or 1–5)"
        ) from None


def _validated(paths, likert, velocity, ranking) -> Responses:
    files = ", ".join(str(p) for p in paths)
    pairs = sorted({(s, m) for s, m, _ in likert} | set(velocity) | set(ranking))
    subjects = tuple(sorted({s for s, _ in pairs}))
    modes = tuple(m for m in MODES if any(pm == m for _, pm in pairs))
    for subject, mode in pairs:
        for item in (*ITEMS, VELOCITY_ITEM):
            present = (subject, mode) in velocity if item is VELOCITY_ITEM else (
                (subject, mode, item.id) in likert)
            if not present:
                raise AnalysisError(
                    f"{files}: subject {subject}, {mode}: missing item {item.id} ({item.text!r})"
                )
    if ranking:
        for subject in subjects:
            given = {m: r for (s, m), r in ranking.items() if s == subject}
            answered = [m for m in modes if (subject, m) in velocity]
            missing = [m for m in answered if m not in given]
            if missing:
                raise AnalysisError(
                    f"{files}: subject {subject}: missing item ranking for {', '.join(missing)}"
                )
            if sorted(given.values()) != list(range(1, len(given) + 1)):
                raise AnalysisError(
                    f"{files}: subject {subject}: item ranking positions "
                    f"{sorted(given.values())} are not a permutation of 1–{len(given)}"
                )
    return Responses(subjects, modes, likert, velocity, ranking)


def item_score(item_id: str, response: int) -> int:
    """Score of a Likert answer: ``8 − r`` for reverse-coded items, else ``r``."""
    return LIKERT_MAX + 1 - response if ITEM_BY_ID[item_id].reverse else response


def scale_score(responses: Responses, subject: str, mode: str, item_ids: Sequence[str]) -> float:
    """Normalised scale score ``Σ score / (7 · n_items)`` of one subject and mode."""
    scores = [item_score(i, responses.likert[(subject, mode, i)]) for i in item_ids]
    return sum(scores) / (LIKERT_MAX * len(scores))


def score_tables(responses: Responses) -> list[SubjectModeTable]:
    """Normalised score per subject and mode: one table per scale, then per single item."""
    measures = [*SCALES.items(), *((name, (i,)) for name, i in SINGLE_ITEMS.items())]
    tables = []
    for name, item_ids in measures:
        data = {
            s: {m: scale_score(responses, s, m, item_ids)
                for m in responses.modes if (s, m, item_ids[0]) in responses.likert}
            for s in responses.subjects
        }
        tables.append(SubjectModeTable.from_mapping(name, data, responses.modes))
    return tables


def ranking_scores(responses: Responses) -> dict[str, float]:
    """Aggregate ranking per mode: ``Σ_subjects (4 − position)`` (0 = least preferred)."""
    n_modes = len(MODES)
    return {
        m: float(sum(n_modes - r for (_, mm), r in responses.ranking.items() if mm == m))
        for m in responses.modes
    }


def ranking_normalized(responses: Responses) -> dict[str, float]:
    """Aggregate ranking normalised by its maximum ``3 · n_subjects_ranking``."""
    n = len({s for s, _ in responses.ranking})
    if n == 0:
        return {}
    top = (len(MODES) - 1) * n
    return {m: v / top for m, v in ranking_scores(responses).items()}


def velocity_histogram(responses: Responses) -> dict[str, np.ndarray]:
    """Counts of each velocity category (Too slow … Too fast) per mode."""
    out = {}
    for mode in responses.modes:
        counts = np.zeros(len(VELOCITY_CATEGORIES), dtype=int)
        for (_, m), c in responses.velocity.items():
            if m == mode:
                counts[c - 1] += 1
        out[mode] = counts
    return out
