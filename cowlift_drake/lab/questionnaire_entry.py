"""The questionnaire after each mode, typed in at the terminal and checked as it is typed.

The items are the analysis's (:data:`cowlift_drake.analysis.questionnaire.ITEMS`, Hoffman 2019,
7-point Likert, 1 = strongly disagree … 7 = strongly agree), then the velocity item (one of
``Too slow, Slow, Adequate, Fast, Too fast`` or 1–5). An answer is validated with the same rules
as the questionnaire file reader (:func:`~cowlift_drake.analysis.questionnaire.parse_likert`);
an answer out of range is refused on the spot and the item asked again. The rows are those of
the analysis's questionnaire CSV (``subject,mode,item,response``), so the session's files feed
``cowlift analyze questionnaire`` directly. The ranking of the modes (1 = most preferred) is asked
once, after the last mode.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from cowlift_drake.analysis.questionnaire import (
    ITEMS,
    RANKING_ITEM,
    VELOCITY_CATEGORIES,
    VELOCITY_ITEM,
    parse_likert,
    parse_rank,
    parse_velocity,
)
from cowlift_drake.errors import AnalysisError

Ask = Callable[[str], str]
Say = Callable[[str], None]
COLUMNS = ("subject", "mode", "item", "response")


def _ask_until_valid(ask: Ask, say: Say, prompt: str, parse: Callable[[str], int]) -> int:
    while True:
        text = ask(prompt).strip()
        try:
            return parse(text)
        except AnalysisError as exc:
            say(f"  refused: {exc}; type it again")


def ask_mode_questionnaire(subject: str, label: str, ask: Ask, say: Say) -> list[tuple]:
    """Ask every Likert item and the velocity item for mode ``label``; the CSV rows."""
    rows = []
    n = len(ITEMS) + 1
    for i, item in enumerate(ITEMS, start=1):
        value = _ask_until_valid(
            ask, say, f"[{label} {i}/{n}] {item.text} (1 = strongly disagree … 7 = strongly "
            "agree): ", lambda t, item=item: parse_likert(t, f"item {item.id}"))
        rows.append((subject, label, item.id, str(value)))
    velocity = _ask_until_valid(
        ask, say, f"[{label} {n}/{n}] {VELOCITY_ITEM.text} ({', '.join(VELOCITY_CATEGORIES)} "
        "or 1–5): ", lambda t: parse_velocity(t, f"item {VELOCITY_ITEM.id}"))
    rows.append((subject, label, VELOCITY_ITEM.id, VELOCITY_CATEGORIES[velocity - 1]))
    return rows


def ask_ranking(subject: str, labels: Sequence[str], ask: Ask, say: Say) -> list[tuple]:
    """Ask the rank position of every mode (a permutation of 1…n, refused otherwise)."""
    n = len(labels)
    while True:
        ranks = {}
        for label in labels:
            ranks[label] = _ask_until_valid(
                ask, say, f"[ranking] position of {label} (1 = most preferred … {n}): ",
                lambda t, label=label: parse_rank(t, n, f"ranking of {label}"))
        if sorted(ranks.values()) == list(range(1, n + 1)):
            return [(subject, label, RANKING_ITEM.id, str(r)) for label, r in ranks.items()]
        say(f"  refused: the positions {sorted(ranks.values())} are not 1…{n} once each; "
            "rank the modes again")


def template_rows(subject: str, label: str) -> list[tuple]:
    """The rows of one mode with empty responses (to fill in later)."""
    return [(subject, label, item.id, "") for item in (*ITEMS, VELOCITY_ITEM)]
