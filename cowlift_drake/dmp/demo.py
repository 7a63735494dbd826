"""Joint-space demonstrations: the CSV file format, its loader and writer, and a validator.

File format (``.csv``, UTF-8 with or without a byte-order mark, comma separated)
-------------------------------------------------------------------------------
::

    # optional comment lines starting with '#', anywhere before the header
    t_s,J1_rad,J2_rad,J3_rad,J4_rad,J5_rad,J6_rad
    0.000,0.0,-0.30,0.50,0.0,0.80,-0.20
    0.005,...

- The first non-comment line is the header. Its first column is ``t_s`` (time in seconds); every
  other column is ``<joint>_rad``: the joint's name followed by its unit, radians. Joint names are
  non-empty, unique, and made of letters, digits, ``_``, ``-`` and ``.``.
- One row per sample, as many fields as header columns, decimal numbers such as ``-1.5e-3``
  (``nan``/``inf``, ``1_000``, hex and other forms rejected). A cell may be wrapped in double
  quotes; a quote never spans lines.
- Time stamps strictly increase; any spacing and any origin (a recorder's clock) are allowed; the
  demonstration lasts between :data:`DEMO_DURATION_RANGE_S` (1 ms and 24 h).
- Every joint value lies within ±:data:`MAX_ABS_JOINT_RAD` (two turns: anything beyond is not a
  robot's joint angle), and, when the caller passes ``joint_limits_rad`` (the robot's ranges, e.g.
  :data:`CRX25IA_JOINT_LIMITS_RAD` or a plant's position limits), within the joint's range.
- Blank lines are ignored. Errors name the file and the line (1-based) or the column at fault.

:func:`save_demo` writes this format atomically with round-trip exact numbers. The shipped example
is ``scenarios/demos/cowl_lip_demo.csv`` (:data:`cowlift_drake.paths.DEFAULT_DEMO`).
"""

from __future__ import annotations

import csv
import math
import os
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cowlift_drake.errors import DemoError
from cowlift_drake.fileio import write_csv_atomic

__all__ = [
    "CRX25IA_JOINT_LIMITS_RAD",
    "DEMO_DURATION_RANGE_S",
    "JOINT_COLUMN_SUFFIX",
    "MAX_ABS_JOINT_RAD",
    "TIME_COLUMN",
    "Demo",
    "JointLimits",
    "check_joint_limits",
    "load_demo",
    "minimum_jerk",
    "minimum_jerk_demo",
    "save_demo",
    "validate_demo",
]

#: Name of the time column (seconds).
TIME_COLUMN = "t_s"
#: Suffix of every joint column (radians).
JOINT_COLUMN_SUFFIX = "_rad"
_NAME_RE = re.compile(r"^[A-Za-z0-9_.\-]+$")
#: A decimal number as written by any CSV tool: ``12``, ``-0.5``, ``.5``, ``1.5e-3``. Python's
#: ``float`` also takes ``1_000``, ``infinity`` and surrounding Unicode spaces; those are refused.
_NUMBER_RE = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_NON_FINITE = {"nan", "inf", "infinity"}

#: No revolute joint of an arm turns further than two turns either way: a joint value beyond this
#: is not a joint angle (a unit mix-up such as degrees for radians, or a corrupt file) and is
#: refused whatever the robot.
MAX_ABS_JOINT_RAD = 4.0 * math.pi

#: Joint ranges of the shipped FANUC CRX-25iA (``models/crx25ia/crx25ia.urdf``, FANUC's data sheet),
#: by the model's joint names, in rad: J1 ±179.9°, J2 ±179.9°, J3 ±270°, J4 ±190°, J5 ±179.9°,
#: J6 ±225°. ``cowlift dmp`` checks demonstrations against them; the planner uses the plant's
#: limits (which a test keeps equal to this table).
CRX25IA_JOINT_LIMITS_RAD: dict[str, tuple[float, float]] = {
    name: (-math.radians(deg), math.radians(deg))
    for name, deg in (("joint_1", 179.9), ("joint_2", 179.9), ("joint_3", 270.0),
                      ("joint_4", 190.0), ("joint_5", 179.9), ("joint_6", 225.0))
}
#: Shortest and longest demonstration a file may hold [s] (outside: a unit error in ``t_s``).
DEMO_DURATION_RANGE_S = (1e-3, 86400.0)
#: Joint ranges (lower, upper) in rad: by joint name, or one pair per joint column in order.
JointLimits = Mapping[str, tuple[float, float]] | Sequence[tuple[float, float]]
#: Values this close outside a range (rad) are still accepted (a recorder's rounding at a limit).
_LIMIT_TOLERANCE_RAD = 1e-9


def _default_names(n_joints: int) -> tuple[str, ...]:
    return tuple(f"j{i + 1}" for i in range(n_joints))


def _check_names(joint_names: Sequence[str], n_joints: int, source: str) -> tuple[str, ...]:
    names = tuple(joint_names)
    if len(names) != n_joints:
        raise DemoError(f"{source}: {len(names)} joint names for {n_joints} joint columns")
    for i, name in enumerate(names):
        if not isinstance(name, str) or not _NAME_RE.match(name):
            raise DemoError(
                f"{source}: joint {i} name {name!r} must be non-empty and use only letters, "
                "digits, '_', '-' or '.'"
            )
    seen: dict[str, int] = {}
    for i, name in enumerate(names):
        if name in seen:
            raise DemoError(f"{source}: joint name '{name}' is used by joints {seen[name]} and {i}")
        seen[name] = i
    return names


def _limit_table(
    limits: JointLimits, names: tuple[str, ...], source: str
) -> tuple[np.ndarray, np.ndarray]:
    """``(lower, upper)`` arrays (n,) of ``limits`` for the joints ``names``."""
    if isinstance(limits, Mapping):
        unknown = [n for n in names if n not in limits]
        if unknown:
            raise DemoError(
                f"{source}: column '{unknown[0]}{JOINT_COLUMN_SUFFIX}': '{unknown[0]}' is not a "
                f"joint of the robot (its joints: {', '.join(limits)})"
            )
        missing = [n for n in limits if n not in names]
        if missing:
            raise DemoError(
                f"{source}: missing column(s) "
                f"{', '.join(repr(n + JOINT_COLUMN_SUFFIX) for n in missing)} (the robot's joints: "
                f"{', '.join(limits)})"
            )
        pairs = [limits[n] for n in names]
    else:
        pairs = list(limits)
        if len(pairs) != len(names):
            raise DemoError(
                f"{source}: {len(names)} joint columns, the robot has {len(pairs)} joints"
            )
    table = np.array(pairs, dtype=float).reshape(len(names), 2)
    return table[:, 0], table[:, 1]


def check_joint_limits(
    q: np.ndarray,
    joint_names: Sequence[str],
    joint_limits_rad: JointLimits | None,
    source: str = "<array>",
    label: Callable[[int], str] = lambda i: f"sample {i}",
) -> None:
    """Refuse joint values that are not joint angles or lie outside the robot's ranges.

    Every ``|q| ≤`` :data:`MAX_ABS_JOINT_RAD`; with ``joint_limits_rad`` (by name, e.g.
    :data:`CRX25IA_JOINT_LIMITS_RAD`, or one ``(lower, upper)`` per column) also ``lower ≤ q ≤
    upper`` (within 1e-9 rad). The :class:`DemoError` names ``source``, the sample (``label``), the
    joint and its range.
    """
    q = np.asarray(q, dtype=float)
    names = tuple(joint_names)
    wild = np.argwhere(np.abs(q) > MAX_ABS_JOINT_RAD)
    if wild.size:
        i, j = (int(v) for v in wild[0])
        raise DemoError(
            f"{source}: {label(i)}: joint '{names[j]}' is {float(q[i, j]):.6g} rad; a joint angle "
            f"is within ±{MAX_ABS_JOINT_RAD:.4g} rad (two turns), not a position in radians?"
        )
    if joint_limits_rad is None:
        return
    lower, upper = _limit_table(joint_limits_rad, names, source)
    outside = np.argwhere((q < lower - _LIMIT_TOLERANCE_RAD) | (q > upper + _LIMIT_TOLERANCE_RAD))
    if outside.size:
        i, j = (int(v) for v in outside[0])
        value = float(q[i, j])
        raise DemoError(
            f"{source}: {label(i)}: joint '{names[j]}' is {value:.6g} rad "
            f"({math.degrees(value):.2f}°), outside its range [{lower[j]:.6g}, {upper[j]:.6g}] rad "
            f"([{math.degrees(lower[j]):.1f}°, {math.degrees(upper[j]):.1f}°])"
        )


def _validate(
    t_s: np.ndarray,
    q: np.ndarray,
    joint_names: Sequence[str] | None,
    source: str,
    min_samples: int,
    label: Callable[[int], str],
    joint_limits_rad: JointLimits | None = None,
) -> tuple[str, ...]:
    """Shared checks; ``label(i)`` names sample ``i`` (array index or file line)."""
    if t_s.ndim != 1:
        raise DemoError(f"{source}: t_s must be a 1-D array of time stamps, got shape {t_s.shape}")
    if q.ndim != 2:
        raise DemoError(
            f"{source}: q must be an (N samples, n joints) array, got shape {q.shape}"
            + (" (use q.reshape(-1, 1) for one joint)" if q.ndim == 1 else "")
        )
    n_samples, n_joints = q.shape
    if t_s.shape[0] != n_samples:
        raise DemoError(f"{source}: {t_s.shape[0]} time stamps but {n_samples} joint samples")
    if n_joints < 1:
        raise DemoError(f"{source}: the demo has no joint columns")
    names = _default_names(n_joints) if joint_names is None else joint_names
    names = _check_names(names, n_joints, source)
    if n_samples < min_samples:
        raise DemoError(
            f"{source}: the demo has {n_samples} samples; at least {min_samples} are needed"
        )
    bad_t = np.flatnonzero(~np.isfinite(t_s))
    if bad_t.size:
        i = int(bad_t[0])
        raise DemoError(f"{source}: {label(i)}: time stamp t_s is {float(t_s[i])!r}; must be finite")
    bad_q = np.argwhere(~np.isfinite(q))
    if bad_q.size:
        i, j = (int(v) for v in bad_q[0])
        raise DemoError(f"{source}: {label(i)}: joint '{names[j]}' is {float(q[i, j])!r}; must be finite")
    steps = np.diff(t_s)
    bad = np.flatnonzero(steps <= 0.0)
    if bad.size:
        i = int(bad[0]) + 1
        kind = "duplicated" if t_s[i] == t_s[i - 1] else "decreasing"
        raise DemoError(
            f"{source}: {label(i)}: time stamps must strictly increase ({kind}): t_s = "
            f"{float(t_s[i])!r} s after {float(t_s[i - 1])!r} s at {label(i - 1)}"
        )
    check_joint_limits(q, names, joint_limits_rad, source, label)
    return names


def validate_demo(
    t_s: np.ndarray,
    q: np.ndarray,
    joint_names: Sequence[str] | None = None,
    source: str = "<array>",
    *,
    min_samples: int = 2,
    joint_limits_rad: JointLimits | None = None,
) -> None:
    """Check a demonstration; raise :class:`DemoError` naming ``source`` and the bad sample/joint.

    ``t_s`` (N,) in s strictly increasing and finite, ``q`` (N, n) in rad finite, ``N >=
    min_samples``, ``joint_names`` (if given) n unique valid names, joint values as in
    :func:`check_joint_limits`. Samples are named by their 0-based index.
    """
    try:
        t_arr = np.asarray(t_s, dtype=float)
        q_arr = np.asarray(q, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DemoError(
            f"{source}: time stamps and joint samples must be numbers ({exc})"
        ) from None
    _validate(t_arr, q_arr, joint_names, source, int(min_samples), lambda i: f"sample {i}",
              joint_limits_rad)


@dataclass(frozen=True)
class Demo:
    """One demonstration: ``t_s`` (N,) time stamps in s, ``q`` (N, n) joint positions in rad,
    ``joint_names`` (n,). Validated on construction (arrays are copied and made read-only);
    ``joint_names=None`` gives ``j1..jn``."""

    t_s: np.ndarray
    q: np.ndarray
    joint_names: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        t = np.array(self.t_s, dtype=float)
        q = np.array(self.q, dtype=float)
        names = _validate(t, q, self.joint_names, "demo", 2, lambda i: f"sample {i}")
        t.setflags(write=False)
        q.setflags(write=False)
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "joint_names", names)

    @property
    def n_samples(self) -> int:
        return int(self.q.shape[0])

    @property
    def n_joints(self) -> int:
        return int(self.q.shape[1])

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])


def _read_text(source: Path) -> str:
    """The file's text (UTF-8, an optional byte-order mark removed); one-line errors."""
    if source.is_dir():
        raise DemoError(f"{source}: is a directory, expected a demonstration CSV file")
    try:
        data = source.read_bytes()
    except FileNotFoundError:
        raise DemoError(f"{source}: no such demonstration file") from None
    except OSError as exc:
        raise DemoError(
            f"{source}: cannot read the demonstration ({exc.strerror or exc})"
        ) from None
    nul = data.find(b"\x00")
    if nul >= 0:
        line = data.count(b"\n", 0, nul) + 1
        raise DemoError(
            f"{source}, line {line}: binary data (a NUL byte); expected a demonstration CSV "
            "text file"
        )
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise DemoError(
            f"{source}, line {line}: cannot read the demonstration: byte "
            f"0x{data[exc.start]:02x} is not UTF-8 text (save the CSV as UTF-8)"
        ) from None


def _parse_cell(cell: str, where: str) -> float:
    if _NUMBER_RE.fullmatch(cell):
        value = float(cell)
        if math.isfinite(value):
            return value
    elif cell.lower().lstrip("+-") not in _NON_FINITE:
        raise DemoError(f"{where}: {cell!r} is not a number")
    raise DemoError(f"{where}: {cell!r} is not finite")


def load_demo(
    path: str | os.PathLike[str], *, joint_limits_rad: JointLimits | None = None
) -> Demo:
    """Read a demonstration CSV (module docstring); :class:`DemoError` names file and line.

    ``joint_limits_rad`` (by joint name or by column, see :func:`check_joint_limits`) refuses
    samples outside the robot's joint ranges; without it only non-angles are refused.
    """
    source = Path(path)
    text = _read_text(source)
    header: list[str] | None = None
    header_line = 0
    rows: list[list[float]] = []
    lines: list[int] = []
    for line_no, line in enumerate(text.splitlines(), start=1):
        try:  # one line at a time: a stray quote cannot swallow the rest of the file
            fields = next(csv.reader([line], strict=True, skipinitialspace=True), [])
        except csv.Error as exc:
            raise DemoError(
                f"{source}, line {line_no}: malformed CSV ({exc}; a stray '\"'?)"
            ) from None
        cells = [cell.strip() for cell in fields]
        if not cells or all(cell == "" for cell in cells):
            continue
        if cells[0].startswith("#"):
            if header is None:
                continue
            raise DemoError(f"{source}, line {line_no}: comment lines must precede the header")
        if header is None:
            header, header_line = cells, line_no
            continue
        if len(cells) != len(header):
            raise DemoError(
                f"{source}, line {line_no}: {len(cells)} fields, the header has {len(header)}"
            )
        rows.append([
            _parse_cell(cell, f"{source}, line {line_no}, column '{column}'")
            for column, cell in zip(header, cells, strict=True)
        ])
        lines.append(line_no)
    if header is None:
        raise DemoError(f"{source}: empty file, expected a header '{TIME_COLUMN},<joint>_rad,...'")
    where = f"{source}, line {header_line} (header)"
    if header[0] != TIME_COLUMN:
        raise DemoError(f"{where}: first column must be '{TIME_COLUMN}', got {header[0]!r}")
    if len(header) < 2:
        raise DemoError(f"{where}: no joint columns after '{TIME_COLUMN}'")
    first_seen: dict[str, int] = {}
    for k, column in enumerate(header, start=1):
        if column in first_seen:
            raise DemoError(
                f"{where}: columns {first_seen[column]} and {k} are both {column!r}"
            )
        first_seen[column] = k
    names = []
    for column in header[1:]:
        if not column.endswith(JOINT_COLUMN_SUFFIX) or column == JOINT_COLUMN_SUFFIX:
            raise DemoError(
                f"{where}: column {column!r} must be '<joint>{JOINT_COLUMN_SUFFIX}' (joint "
                "positions in radians)"
            )
        names.append(column[: -len(JOINT_COLUMN_SUFFIX)])
    _check_names(names, len(names), where)
    data = np.array(rows, dtype=float).reshape(len(rows), len(header))
    t_s, q = data[:, 0], data[:, 1:]
    final = _validate(t_s, q, names, str(source), 2, lambda i: f"line {lines[i]}",
                      joint_limits_rad)
    duration = float(t_s[-1] - t_s[0])
    lo, hi = DEMO_DURATION_RANGE_S
    if not lo <= duration <= hi:
        raise DemoError(
            f"{source}: column '{TIME_COLUMN}': the demonstration lasts {duration:.6g} s (lines "
            f"{lines[0]}–{lines[-1]}); expected {lo:g} s to {hi:g} s (time in seconds?)"
        )
    return Demo(t_s=t_s, q=q, joint_names=final)


def save_demo(path: str | os.PathLike[str], demo: Demo) -> None:
    """Write ``demo`` as CSV (module docstring), atomically (temporary file, then rename)."""
    if not isinstance(demo, Demo):
        raise DemoError(f"save_demo expects a Demo, got {type(demo).__name__}")
    target = Path(path)
    header = [TIME_COLUMN] + [f"{name}{JOINT_COLUMN_SUFFIX}" for name in demo.joint_names]
    write_csv_atomic(
        target, header,
        ([float(t)] + [float(v) for v in row] for t, row in zip(demo.t_s, demo.q, strict=True)),
        lineterminator="\n", encoding="utf-8",
        preamble="# cowlift_drake demonstration: time in s, joint positions in rad\n",
        suffix="", mkdir=False, permissions=None, fsync=True,
    )


def minimum_jerk(s: np.ndarray | float) -> np.ndarray:
    """Minimum-jerk profile ``10 s³ − 15 s⁴ + 6 s⁵`` of normalized time ``s`` (clipped to [0, 1])."""
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    return s**3 * (10.0 + s * (-15.0 + 6.0 * s))


def minimum_jerk_demo(
    q_start: Sequence[float],
    q_goal: Sequence[float],
    *,
    duration_s: float = 10.0,
    n_samples: int = 2000,
    bump_rad: Sequence[float] | None = None,
    bump_center: float = 0.45,
    bump_half_width: float = 0.25,
    joint_names: Sequence[str] | None = None,
) -> Demo:
    """A smooth joint-space demonstration for tests, benchmarks and examples.

    (Closed form in joint space; the study's hand-guided demonstration of a user's Cartesian
    path is :func:`cowlift_drake.dmp.teaching.synthesize_demo`.)

    Minimum-jerk from ``q_start`` to ``q_goal`` (rad) plus a via-point bump of height ``bump_rad``
    per joint: ``(1 − u²)⁵`` with ``u = (s − bump_center)/bump_half_width`` on its support, ``s =
    t/duration_s`` (four times continuously differentiable). The demo starts and ends at rest
    exactly at ``q_start``/``q_goal``; ``n_samples`` uniform samples over ``[0, duration_s]``.
    """
    start = np.asarray(q_start, dtype=float).reshape(-1)
    goal = np.asarray(q_goal, dtype=float).reshape(-1)
    if start.shape != goal.shape:
        raise DemoError(f"q_start has {start.size} joints but q_goal has {goal.size}")
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise DemoError(f"duration_s must be finite and > 0, got {duration_s!r}")
    if not (
        0.0 < bump_half_width
        and 0.0 <= bump_center - bump_half_width
        and bump_center + bump_half_width <= 1.0
    ):
        raise DemoError(
            f"the bump [{bump_center} ± {bump_half_width}] must lie inside the motion [0, 1]"
        )
    bump = np.zeros_like(start) if bump_rad is None else np.asarray(bump_rad, float).reshape(-1)
    if bump.shape != start.shape:
        raise DemoError(f"bump_rad has {bump.size} joints but q_start has {start.size}")
    t = np.linspace(0.0, duration_s, int(n_samples))
    s = t / duration_s
    u = (s - bump_center) / bump_half_width
    shape = np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 5, 0.0)
    q = start + (goal - start) * minimum_jerk(s)[:, None] + bump * shape[:, None]
    return Demo(t_s=t, q=q, joint_names=None if joint_names is None else tuple(joint_names))
