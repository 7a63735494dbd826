"""The study file (``scenarios/study.yaml``): cohort, modes, transports, seeds.

A study references a base scenario (the workcell, limits, velocity scaling, default human) and
defines who takes part and what they do::

    scenario: cowl_lip_transport.yaml     # relative to the study file
    seed: 2025                            # every random number of the study derives from it
    modes: [dmp, bitrrt, dmp_v, bitrrt_v] # run in a random order per user
    transports: [section_1, section_2, section_3]   # default: all of the scenario
    users:
    - {name: u01, sex: female, height_m: 1.60, top_height_offset_m: 0.01, pace: 0.95}
    - {name: u07, sex: male, height_m: 1.76, prefers_low_path: true}

Every field is documented on the dataclasses below; omitted fields take those defaults.
:func:`load_study` reports a bad file as ``<file>: <field.path>: <what was expected>``.

Seeds: :func:`derive_seed` maps ``(study seed, label, ...)`` to a 31-bit integer through
``numpy.random.SeedSequence`` (labels hashed with CRC-32, so the mapping is the same in every
process and Python run). The demo noise, the demo's start/goal imprecision, each run's human
noise and each BiTRRT query get their own derived seed, so a run's numbers do not depend on
which other runs were done before it, in which process, or in which order.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cowlift_drake.errors import ScenarioError
from cowlift_drake.modes import MODE_NAMES
from cowlift_drake.scenario import Scenario, load_scenario
from cowlift_drake.scenario_files import resolve_path
from cowlift_drake.schema import load_typed_yaml

#: The paper's four modes, in its table order (:data:`cowlift_drake.modes.MODE_NAMES`).
PAPER_MODES = MODE_NAMES
SEXES = ("female", "male")


@dataclass
class PreferenceModel:
    """How a simulated user's preferred transport path follows from their body (SI units).

    The top of the preferred TCP path (world z, m) of a user of height H (m)::

        z_top(H) = top_height_at_ref_m + top_height_per_m · (H − ref_height_m) + offset

    (``offset`` = the user's ``top_height_offset_m``), unless the user gives
    ``preferred_top_height_m`` or ``prefers_low_path`` (then ``low_top_height_m``). The lift of
    the taught path over the straight start–goal line is ``z_top − z_chord`` (chord midpoint),
    clipped to ``[min_lift_m, max_lift_m]`` (below ``min_lift_m`` the part would graze the table
    or fixture, above ``max_lift_m`` the robot's reach ends). ``top_height_per_m`` > 1 encodes
    the paper's observation that taller users carried the part relatively higher (their height
    ratio rises with height); it is a modelling assumption, not a measured value.

    Arm length: ``arm_length_ratio · H`` (shoulder to fingertip, ≈ 0.44 H in anthropometric
    tables). The simulated partner never leads the part by more than ``lead_per_arm_length``
    arm lengths (``HumanParams.max_lead_m``).

    ``toward_base_m`` / ``bump_sharpness``: the default path shape (how far the user pulls the
    part toward the robot base at mid-path; the exponent k of the lift profile sin(πu)^k, k < 1
    is flat-topped: lift, carry, lower). ``demo_offset_m``: a demo's start and goal are off the
    section poses by up to this much per axis (uniform, from the user's seed), as a
    hand-guided demo is.
    """

    ref_height_m: float = 1.75
    top_height_at_ref_m: float = 1.28
    top_height_per_m: float = 1.3
    low_top_height_m: float = 1.10
    min_lift_m: float = 0.10
    max_lift_m: float = 0.55
    toward_base_m: float = 0.15
    bump_sharpness: float = 0.5
    arm_length_ratio: float = 0.44
    lead_per_arm_length: float = 0.33
    demo_offset_m: float = 0.04


@dataclass
class UserConfig:
    """One simulated participant.

    Body and path preference: ``height_m`` (m), ``sex`` (``female``/``male``, reported only),
    ``top_height_offset_m`` (personal deviation from the cohort's preferred top height, m),
    ``preferred_top_height_m`` (explicit top height, m; overrides the model),
    ``prefers_low_path`` (carries low whatever the height, like the paper's 176 cm user; such
    users are left out of the height-trend correlation), ``toward_base_m`` /
    ``bump_sharpness`` (path shape; ``null`` = the cohort's), ``demo_duration_s`` (how long the
    demonstration takes, s).

    Timing preference of the simulated partner (:class:`~cowlift_drake.systems.partner.human.HumanParams`
    fields; ``null`` = the base scenario's ``human``): ``pace`` (preferred progress rate relative
    to the planned timing), ``ready_time_s`` (getting ready at the start, s),
    ``placement_pace`` (relative rate at the fixture).
    """

    name: str = ""
    sex: str = "male"
    height_m: float = 1.75
    top_height_offset_m: float = 0.0
    preferred_top_height_m: float | None = None
    prefers_low_path: bool = False
    toward_base_m: float | None = None
    bump_sharpness: float | None = None
    demo_duration_s: float = 10.0
    pace: float | None = None
    ready_time_s: float | None = None
    placement_pace: float | None = None


@dataclass
class TeachingConfig:
    """Where users demonstrate: from near ``start_frame`` to near ``goal_frame`` (TCP poses),
    on the IK branch picked by ``ik_seed_deg`` (elbow up, wrist down), like the shipped demo."""

    start_frame: str = "table::pick_2"
    goal_frame: str = "fixture::place_2"
    ik_seed_deg: list[float] = field(
        default_factory=lambda: [57.2958, 17.1887, -17.1887, 0.0, -68.7549, 0.0]
    )


@dataclass
class VariabilityConfig:
    """Path variability: ``n_plans`` plans of one query (``transport``, with ``user``'s DMP;
    ``null`` = the first user) per planner, each with its own seed."""

    transport: str = ""
    user: str | None = None
    n_plans: int = 5


@dataclass
class OutputsConfig:
    """Which run the figures show: the trajectory comparison for ``figure_transport``
    (``""`` = the first transport) and the speed-override figure for ``speed_override_user`` /
    ``speed_override_mode`` on that transport (``null`` = the first user)."""

    figure_transport: str = ""
    speed_override_user: str | None = None
    speed_override_mode: str = "dmp_v"


@dataclass
class StudyConfig:
    """A simulated study (see the module docstring).

    ``scenario_overrides``: ``"key.path=value"`` changes of the base scenario (as ``--set`` on
    ``cowlift plan``/``run``; ``cowlift study --set`` appends to them), applied before the
    scenario is checked, so an error names the override's field.
    """

    scenario: str = ""
    scenario_overrides: list[str] = field(default_factory=list)
    seed: int = 0
    modes: list[str] = field(default_factory=lambda: list(PAPER_MODES))
    randomize_mode_order: bool = True
    transports: list[str] | None = None
    repetitions: int = 1
    users: list[UserConfig] = field(default_factory=list)
    preference: PreferenceModel = field(default_factory=PreferenceModel)
    teaching: TeachingConfig = field(default_factory=TeachingConfig)
    variability: VariabilityConfig = field(default_factory=VariabilityConfig)
    outputs: OutputsConfig = field(default_factory=OutputsConfig)
    #: Set by :func:`load_study` (not YAML fields).
    source: str = ""

    @property
    def scenario_path(self) -> Path:
        return resolve_path(self.scenario, Path(self.source).parent)

    def user(self, name: str) -> UserConfig:
        for u in self.users:
            if u.name == name:
                return u
        raise ScenarioError(f"{self.source}: users: no user named {name!r}")


@dataclass(frozen=True)
class RunKey:
    """One run of the study: ``user`` does ``transport`` in ``mode`` (``repetition`` from 0)."""

    user: str
    mode: str
    transport: str
    repetition: int = 0

    @property
    def run_id(self) -> str:
        return f"{self.user}/{self.transport}__{self.mode}__r{self.repetition}"

    def as_dict(self) -> dict:
        return {"user": self.user, "mode": self.mode, "transport": self.transport,
                "repetition": self.repetition}


def derive_seed(seed: int, *labels: object) -> int:
    """A reproducible 31-bit seed from the study seed and labels (see the module docstring)."""
    words = [int(seed) & 0xFFFFFFFF] + [zlib.crc32(str(label).encode()) for label in labels]
    return int(np.random.SeedSequence(words).generate_state(1)[0] & 0x7FFFFFFF)


def mode_order(study: StudyConfig, user: str) -> list[str]:
    """The order in which ``user`` performs the modes: a random permutation seeded by
    ``(seed, "mode_order", user)``, or the listed order if ``randomize_mode_order`` is false."""
    modes = list(study.modes)
    if not study.randomize_mode_order:
        return modes
    rng = np.random.default_rng(derive_seed(study.seed, "mode_order", user))
    return [modes[i] for i in rng.permutation(len(modes))]


def transport_names(study: StudyConfig, scenario: Scenario) -> list[str]:
    """The study's transports (names of the scenario's transports, in the study's order)."""
    names = [t.name or f"transport_{i + 1}" for i, t in enumerate(scenario.transports)]
    if study.transports is None:
        return names
    for i, name in enumerate(study.transports):
        if name not in names:
            raise ScenarioError(
                f"{study.source}: transports[{i}]: {name!r} is not a transport of "
                f"{scenario.source} (it has {names})"
            )
    return list(study.transports)


def run_keys(study: StudyConfig, transports: list[str], users: list[str] | None = None
             ) -> list[RunKey]:
    """Every run, user by user, modes in each user's order, then transports, then repetitions."""
    keys = []
    for u in study.users:
        if users is not None and u.name not in users:
            continue
        for mode in mode_order(study, u.name):
            for rep in range(study.repetitions):
                for tr in transports:
                    keys.append(RunKey(u.name, mode, tr, rep))
    return keys


def _check(cond: bool, where: str, message: str) -> None:
    if not cond:
        raise ValueError(f"{where}: {message}")


def validate_study(study: StudyConfig) -> None:
    """Check what the schema cannot; raise ``ValueError("<field>: ...")``."""
    _check(bool(study.scenario), "scenario", "expected the path of a base scenario file")
    _check(study.seed >= 0, "seed", f"expected an integer ≥ 0, got {study.seed}")
    _check(len(study.modes) > 0, "modes", "expected at least one mode")
    for i, m in enumerate(study.modes):
        _check(m in MODE_NAMES, f"modes[{i}]", f"expected one of {sorted(MODE_NAMES)}, got {m!r}")
    _check(len(set(study.modes)) == len(study.modes), "modes", "a mode is listed twice")
    _check(study.repetitions >= 1, "repetitions", "expected an integer ≥ 1")
    _check(len(study.users) > 0, "users", "expected at least one user")
    seen = set()
    for i, u in enumerate(study.users):
        w = f"users[{i}]"
        _check(bool(u.name) and "/" not in u.name and not u.name.startswith("."), f"{w}.name",
               f"expected a non-empty name without '/', got {u.name!r}")
        _check(u.name not in seen, f"{w}.name", f"user {u.name!r} is listed twice")
        seen.add(u.name)
        _check(u.sex in SEXES, f"{w}.sex", f"expected one of {list(SEXES)}, got {u.sex!r}")
        _check(1.2 <= u.height_m <= 2.2, f"{w}.height_m",
               f"expected a height in [1.2, 2.2] m, got {u.height_m}")
        _check(u.demo_duration_s > 0, f"{w}.demo_duration_s", "expected a number > 0")
        for name in ("pace", "ready_time_s", "placement_pace", "bump_sharpness"):
            v = getattr(u, name)
            _check(v is None or (math.isfinite(v) and v >= 0), f"{w}.{name}",
                   f"expected a number ≥ 0, got {v!r}")
        _check(u.bump_sharpness is None or u.bump_sharpness > 0, f"{w}.bump_sharpness",
               "expected a number > 0")
    p = study.preference
    for name in ("ref_height_m", "top_height_at_ref_m", "low_top_height_m", "max_lift_m",
                 "bump_sharpness", "arm_length_ratio", "lead_per_arm_length"):
        _check(getattr(p, name) > 0, f"preference.{name}", "expected a number > 0")
    _check(p.min_lift_m <= p.max_lift_m, "preference.min_lift_m",
           "expected min_lift_m ≤ max_lift_m")
    _check(p.demo_offset_m >= 0, "preference.demo_offset_m", "expected a number ≥ 0")
    _check(len(study.teaching.ik_seed_deg) == 6, "teaching.ik_seed_deg", "expected 6 numbers")
    for name in ("start_frame", "goal_frame"):
        _check("::" in getattr(study.teaching, name), f"teaching.{name}",
               "expected '<model>::<frame>'")
    _check(study.variability.n_plans >= 0, "variability.n_plans", "expected an integer ≥ 0")
    if study.variability.user is not None:
        _check(study.variability.user in seen, "variability.user",
               f"no user named {study.variability.user!r}")
    if study.outputs.speed_override_user is not None:
        _check(study.outputs.speed_override_user in seen, "outputs.speed_override_user",
               f"no user named {study.outputs.speed_override_user!r}")
    _check(study.outputs.speed_override_mode in MODE_NAMES, "outputs.speed_override_mode",
           f"expected one of {sorted(MODE_NAMES)}")


def load_checked_yaml(cls: type, path: Path, overrides: list[str] | None,
                      validate: Callable[[Any], None]):
    """A study or sweep file (``cls``, a dataclass with ``source`` and ``scenario_overrides``)
    read from ``path``, with ``overrides`` appended to its ``scenario_overrides``, checked by
    ``validate`` (a ``ValueError`` becomes a :class:`ScenarioError` naming the file)."""
    config = load_typed_yaml(cls, path)
    config.source = str(path)
    config.scenario_overrides = [*config.scenario_overrides, *(overrides or [])]
    try:
        validate(config)
    except ValueError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    return config


def load_study(filename: str | Path, *,
               overrides: list[str] | None = None) -> tuple[StudyConfig, Scenario]:
    """Load and validate a study file and its base scenario (ScenarioError naming file + field).

    ``overrides`` (``"key.path=value"``, from ``cowlift study --set``) are appended to the
    study's ``scenario_overrides``."""
    path = Path(filename).resolve()
    study: StudyConfig = load_checked_yaml(StudyConfig, path, overrides, validate_study)
    if not study.scenario_path.is_file():
        raise ScenarioError(f"{path}: scenario: file {study.scenario_path} does not exist")
    scenario = load_scenario(study.scenario_path, overrides=study.scenario_overrides or None)
    names = transport_names(study, scenario)
    for field_name, value in (("variability.transport", study.variability.transport),
                              ("outputs.figure_transport", study.outputs.figure_transport)):
        if value and value not in names:
            raise ScenarioError(f"{path}: {field_name}: {value!r} is not one of {names}")
    return study, scenario
