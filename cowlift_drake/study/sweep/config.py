"""The sweep file (``cowlift sweep SWEEP.yaml``): a base, factors, a design; its points.

A parameter sweep varies fields of a base scenario (or of a study's base scenario) and runs
every point of its design::

    study: study.yaml              # the base: a study (its users teach) ...
    # scenario: cowl_lip_transport.yaml   ... or a scenario (its demo, its human partner)
    scenario_overrides: [simulation.duration_limit_s=30]   # on the base scenario, every point
    seed: 7                        # the random design and sampled factors derive from it
    design: grid                   # every combination of the factors' levels; or `random`
    n_points: 0                    # random design: number of points
    mode: dmp_v                    # unless a factor is named `mode`
    transports: [section_1]        # default: the study's (or the scenario's) transports
    repetitions: 1
    factors:
    - {path: velocity_scaling.rho_max, values: [0.2, 0.5, 1.0]}          # a value list
    - {path: human.pace, range: {start: 0.8, stop: 1.2, num: 3}}          # evenly spaced
    - {path: human.reaction_delay_s, sample: {low: 0.05, high: 0.4, n: 4}} # seeded samples
    - {name: partner, profiles: {calm: {human.pace: 0.9}, brisk: {human.pace: 1.2}}}
    - {name: user, values: [tall, short]}                                # users of the study
    - {name: mode, values: [dmp_v, bitrrt_v]}

A factor's ``path`` is exactly a ``--set`` key path of
:func:`cowlift_drake.scenario.load_scenario` (``limits.tcp_speed_m_s``, ``transports[0].name``);
``profiles`` are named sets of such overrides (a partner profile: pace, delay, noise together).
The two reserved names ``user`` (users of the base study) and ``mode`` (modes of
:mod:`cowlift_drake.modes`) vary who teaches and which planner/scaling runs. With a study base,
a point's ``human.<field>`` values are applied over each user's own timing preference (a
user's ``pace``, ``ready_time_s``, ``placement_pace`` in the study file), so a partner factor
varies what it names for every user (the partner's lead stays bounded by the user's arm
length unless ``human.max_lead_m`` is itself varied).

Designs: ``grid`` = the Cartesian product of the factors' levels, in the listed order (the
last factor varies fastest); ``random`` = ``n_points`` points, each factor's value drawn
independently: a level of a list/profile factor uniformly, a number uniformly in
``[start, stop]`` / ``[low, high]`` (log-uniformly with ``log: true``, rounded with
``integer: true``). A ``sample`` factor in a grid has ``n`` levels drawn once (sorted). Every
draw comes from ``numpy.random.default_rng(derive_seed(seed, "design" | "sample", name))``, so
the points are the same in every run.

:func:`load_sweep` checks every field (``<file>: <field>: <what was expected>``) and every
factor's path and values against the scenario schema before anything runs.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cowlift_drake.errors import ScenarioError
from cowlift_drake.modes import MODE_NAMES
from cowlift_drake.scenario import Scenario, load_scenario
from cowlift_drake.scenario_files import resolve_path
from cowlift_drake.schema import parse_override, split_key_path
from cowlift_drake.study.config import (
    StudyConfig,
    derive_seed,
    load_checked_yaml,
    load_study,
)

DESIGNS = ("grid", "random")
#: Factor names with a meaning of their own (not scenario fields).
USER_FACTOR, MODE_FACTOR = "user", "mode"


@dataclass
class RangeSpec:
    """``num`` evenly spaced numbers from ``start`` to ``stop`` (both included)."""

    start: float = 0.0
    stop: float = 1.0
    num: int = 3


@dataclass
class SampleSpec:
    """``n`` seeded draws, uniform in ``[low, high]`` (``log``: log-uniform; ``integer``:
    rounded to integers)."""

    low: float = 0.0
    high: float = 1.0
    n: int = 3
    log: bool = False
    integer: bool = False


@dataclass
class FactorConfig:
    """One factor: a scenario field ``path`` (``--set`` key path) and exactly one of
    ``values``, ``range``, ``sample``; or a ``name`` and ``profiles`` (name → ``{path:
    value}``); or the reserved ``name`` ``user`` / ``mode`` with ``values``. ``name`` (the
    results table's column) defaults to ``path``."""

    path: str = ""
    name: str = ""
    values: list[Any] | None = None
    range: RangeSpec | None = None
    sample: SampleSpec | None = None
    profiles: dict[str, dict[str, Any]] | None = None

    @property
    def column(self) -> str:
        return self.name or self.path

    @property
    def categorical(self) -> bool:
        """Levels are names (profiles, users, modes, or a list with a non-number)."""
        if self.profiles is not None or self.column in (USER_FACTOR, MODE_FACTOR):
            return True
        return self.values is not None and not all(_is_number(v) for v in self.values)


@dataclass
class SweepConfig:
    """A parameter sweep (module docstring). Exactly one of ``study`` / ``scenario``."""

    study: str = ""
    scenario: str = ""
    scenario_overrides: list[str] = field(default_factory=list)
    seed: int = 0
    design: str = "grid"
    n_points: int = 0
    mode: str = "dmp_v"
    user: str | None = None
    transports: list[str] | None = None
    repetitions: int = 1
    factors: list[FactorConfig] = field(default_factory=list)
    #: Set by :func:`load_sweep` (not YAML fields).
    source: str = ""

    @property
    def base_path(self) -> Path:
        return resolve_path(self.study or self.scenario, Path(self.source).parent)


@dataclass
class SweepBase:
    """The resolved base: the study (None for a scenario base), the base scenario file, the
    overrides every point starts from, and the base scenario loaded with them."""

    study: StudyConfig | None
    scenario_path: Path
    overrides: dict[str, Any]
    scenario: Scenario
    users: list[str]
    transports: list[str]


@dataclass(frozen=True)
class Point:
    """One point of the design: its index and each factor's value (by column), with the
    scenario overrides that realize it."""

    index: int
    values: tuple[tuple[str, Any], ...]
    overrides: tuple[tuple[str, Any], ...]

    @property
    def point_id(self) -> str:
        return f"p{self.index:05d}"

    def value(self, column: str, default: Any = None) -> Any:
        return dict(self.values).get(column, default)


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _check(cond: bool, where: str, message: str) -> None:
    if not cond:
        raise ValueError(f"{where}: {message}")


def validate_sweep(sweep: SweepConfig) -> None:
    """Check what the schema cannot; raise ``ValueError("<field>: ...")``."""
    _check(bool(sweep.study) != bool(sweep.scenario), "study",
           "expected exactly one of 'study' (a study file) and 'scenario' (a scenario file)")
    _check(sweep.seed >= 0, "seed", f"expected an integer ≥ 0, got {sweep.seed}")
    _check(sweep.design in DESIGNS, "design", f"expected one of {list(DESIGNS)}, "
           f"got {sweep.design!r}")
    if sweep.design == "random":
        _check(sweep.n_points >= 1, "n_points", "expected an integer ≥ 1 for design: random")
    _check(sweep.mode in MODE_NAMES, "mode",
           f"expected one of {sorted(MODE_NAMES)}, got {sweep.mode!r}")
    _check(sweep.repetitions >= 1, "repetitions", "expected an integer ≥ 1")
    _check(len(sweep.factors) > 0, "factors", "expected at least one factor")
    seen: set[str] = set()
    for i, f in enumerate(sweep.factors):
        w = f"factors[{i}]"
        kinds = [k for k in ("values", "range", "sample", "profiles")
                 if getattr(f, k) is not None]
        _check(len(kinds) == 1, w, "expected exactly one of values, range, sample, profiles"
               f" (got {kinds or 'none'})")
        _check(bool(f.column), f"{w}.path", "expected a scenario field path (or a name)")
        _check(f.column not in seen, f"{w}.name", f"factor {f.column!r} is listed twice")
        seen.add(f.column)
        reserved = f.column in (USER_FACTOR, MODE_FACTOR)
        if f.profiles is not None:
            _check(bool(f.name) and not f.path, f"{w}.name",
                   "expected a name (and no path) for a factor of profiles")
            _check(len(f.profiles) > 0, f"{w}.profiles", "expected at least one profile")
            for pname, prof in f.profiles.items():
                _check(isinstance(prof, dict) and len(prof) > 0, f"{w}.profiles.{pname}",
                       "expected a mapping of scenario field paths to values")
        elif reserved:
            _check(not f.path and f.values is not None, w,
                   f"expected a list of values (and no path) for the factor {f.column!r}")
        else:
            _check(bool(f.path), f"{w}.path", "expected a scenario field path such as "
                   "limits.tcp_speed_m_s")
            try:
                split_key_path(f.path)
            except ValueError as exc:
                raise ValueError(f"{w}.path: {f.path!r}: {exc}") from None
        if f.values is not None:
            _check(len(f.values) > 0, f"{w}.values", "expected at least one value")
        if f.column == MODE_FACTOR:
            for j, m in enumerate(f.values):
                _check(m in MODE_NAMES, f"{w}.values[{j}]",
                       f"expected one of {sorted(MODE_NAMES)}, got {m!r}")
        if f.column == USER_FACTOR:
            _check(bool(sweep.study), f"{w}.name", "a 'user' factor needs a base study")
        if f.range is not None:
            r = f.range
            _check(r.num >= 1, f"{w}.range.num", "expected an integer ≥ 1")
            _check(r.start <= r.stop, f"{w}.range", "expected start ≤ stop")
        if f.sample is not None:
            s = f.sample
            _check(s.n >= 1, f"{w}.sample.n", "expected an integer ≥ 1")
            _check(s.low < s.high, f"{w}.sample", "expected low < high")
            _check(not s.log or s.low > 0, f"{w}.sample.low", "expected low > 0 with log: true")


# ------------------------------------------------------------------------------- levels
def factor_levels(sweep: SweepConfig, f: FactorConfig) -> list[Any]:
    """The levels of ``f`` in a grid (the values, the range, the sorted samples, the profile
    names)."""
    if f.values is not None:
        return list(f.values)
    if f.profiles is not None:
        return list(f.profiles)
    if f.range is not None:
        return [float(x) for x in np.linspace(f.range.start, f.range.stop, f.range.num)]
    rng = np.random.default_rng(derive_seed(sweep.seed, "sample", f.column))
    return sorted(_draw(f.sample, rng) for _ in range(f.sample.n))


def _draw(s: SampleSpec, rng: np.random.Generator) -> float | int:
    if s.log:
        x = float(math.exp(rng.uniform(math.log(s.low), math.log(s.high))))
    else:
        x = float(rng.uniform(s.low, s.high))
    return round(x) if s.integer else x


def _draw_factor(f: FactorConfig, levels: list[Any], rng: np.random.Generator) -> Any:
    if f.range is not None:
        return float(rng.uniform(f.range.start, f.range.stop))
    if f.sample is not None:
        return _draw(f.sample, rng)
    return levels[int(rng.integers(len(levels)))]


def factor_overrides(f: FactorConfig, value: Any) -> dict[str, Any]:
    """The scenario overrides that give ``f`` the value ``value``."""
    if f.profiles is not None:
        return dict(f.profiles[value])
    if f.column in (USER_FACTOR, MODE_FACTOR):
        return {}
    return {f.path: value}


def design_points(sweep: SweepConfig) -> list[Point]:
    """Every point of the sweep's design (module docstring), in order."""
    levels = [factor_levels(sweep, f) for f in sweep.factors]
    if sweep.design == "grid":
        combos = list(itertools.product(*levels))
    else:
        rng = np.random.default_rng(derive_seed(sweep.seed, "design"))
        combos = [tuple(_draw_factor(f, lv, rng) for f, lv in zip(sweep.factors, levels,
                                                                   strict=True))
                  for _ in range(sweep.n_points)]
    points = []
    for i, combo in enumerate(combos):
        overrides: dict[str, Any] = {}
        for f, v in zip(sweep.factors, combo, strict=True):
            overrides.update(factor_overrides(f, v))
        points.append(Point(i, tuple((f.column, v) for f, v in zip(sweep.factors, combo,
                                                                   strict=True)),
                            tuple(overrides.items())))
    return points


# ------------------------------------------------------------------------------- loading
def _base_overrides(texts: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for t in texts:
        key, value = parse_override(t)
        out[key] = value
    return out


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def _check_factor_values(sweep: SweepConfig, base: SweepBase) -> None:
    """Every factor's path and values against the scenario schema (one scenario load each)."""
    for i, f in enumerate(sweep.factors):
        w = f"factors[{i}]"
        if f.column == USER_FACTOR:
            for j, u in enumerate(f.values):
                if u not in base.users:
                    raise ScenarioError(f"{sweep.source}: {w}.values[{j}]: {u!r} is not a user "
                                        f"of {base.study.source} (it has {base.users})")
            continue
        if f.column == MODE_FACTOR:
            continue
        if f.profiles is not None:
            cases = [(f"{w}.profiles.{name}", prof) for name, prof in f.profiles.items()]
        elif f.values is not None:
            cases = [(f"{w}.values[{j}]", {f.path: v}) for j, v in enumerate(f.values)]
        elif f.range is not None:
            cases = [(f"{w}.range.{k}", {f.path: getattr(f.range, k)})
                     for k in ("start", "stop")]
        else:
            s = f.sample
            cases = [(f"{w}.sample.{k}", {f.path: round(getattr(s, k)) if s.integer
                                          else getattr(s, k)}) for k in ("low", "high")]
        for where, overrides in cases:
            try:
                load_scenario(base.scenario_path, overrides={**base.overrides, **overrides})
            except ScenarioError as exc:
                raise ScenarioError(f"{sweep.source}: {where}: {_one_line(exc)}") from None


def load_sweep(filename: str | Path, *, overrides: list[str] | None = None
               ) -> tuple[SweepConfig, SweepBase]:
    """Load and check a sweep file, its base and every factor (ScenarioError naming the file
    and the field). ``overrides`` (``cowlift sweep --set``) are appended to
    ``scenario_overrides``."""
    path = Path(filename).resolve()
    sweep: SweepConfig = load_checked_yaml(SweepConfig, path, overrides, validate_sweep)
    field_name = "study" if sweep.study else "scenario"
    if not sweep.base_path.is_file():
        raise ScenarioError(f"{path}: {field_name}: file {sweep.base_path} does not exist")
    try:
        base_overrides = _base_overrides(sweep.scenario_overrides)
    except ScenarioError as exc:
        raise ScenarioError(f"{path}: scenario_overrides: {_one_line(exc)}") from None
    if sweep.study:
        study, _ = load_study(sweep.base_path)
        scenario_path = study.scenario_path
        base_overrides = {**_base_overrides(study.scenario_overrides), **base_overrides}
        users = [u.name for u in study.users]
    else:
        study, scenario_path, users = None, sweep.base_path, []
    try:
        scenario = load_scenario(scenario_path, overrides=base_overrides or None)
    except ScenarioError as exc:
        raise ScenarioError(f"{path}: scenario_overrides: {_one_line(exc)}") from None
    names = [t.name or f"transport_{i + 1}" for i, t in enumerate(scenario.transports)]
    if sweep.transports is not None:
        for i, name in enumerate(sweep.transports):
            if name not in names:
                raise ScenarioError(f"{path}: transports[{i}]: {name!r} is not a transport of "
                                    f"{scenario.source} (it has {names})")
        transports = list(sweep.transports)
    elif study is not None and study.transports is not None:
        transports = list(study.transports)
    else:
        transports = names
    if sweep.user is not None and sweep.user not in users:
        raise ScenarioError(f"{path}: user: {sweep.user!r} is not a user of the base study "
                            f"(it has {users})")
    base = SweepBase(study, scenario_path, base_overrides, scenario, users, transports)
    _check_factor_values(sweep, base)
    return sweep, base


def point_scenario(sweep: SweepConfig, base: SweepBase, point: Point) -> Scenario:
    """The base scenario with ``point``'s overrides (a combination the factors' own checks
    did not see is refused naming the point)."""
    try:
        return load_scenario(base.scenario_path,
                             overrides={**base.overrides, **dict(point.overrides)})
    except ScenarioError as exc:
        values = ", ".join(f"{k}={v!r}" for k, v in point.values)
        raise ScenarioError(f"{sweep.source}: point {point.point_id} ({values}): "
                            f"{_one_line(exc)}") from None
