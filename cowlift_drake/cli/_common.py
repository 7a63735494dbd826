"""What several sub-commands share: the scenario arguments, ``--transport``, progress bars, the
summary lines of a transport (``cowlift run`` and ``cowlift run --hardware``)."""

from __future__ import annotations

import argparse
import json
import signal
from collections.abc import Callable
from pathlib import Path

from tqdm import tqdm

from cowlift_drake.errors import CowliftError

# No monitor thread: a bar is only updated between the 50 ms chunks of a run (and a monitor
# thread would wake inside the real-time loop of ``cowlift run --hardware``).
tqdm.monitor_interval = 0


def stop_on_signals(target) -> None:
    """SIGTERM and SIGINT end a long-running command cleanly: they call ``target()`` if it is
    callable, else set ``target.stop_requested = True`` (the bridges, doubles and the driver
    poll that flag, finish their loop, stop their peer and write their report)."""
    stop: Callable[[], None] = (target if callable(target)
                                else lambda: setattr(target, "stop_requested", True))

    def handler(_signum, _frame):
        stop()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


def add_scenario_arguments(p, help_text: str = "scenario YAML") -> None:
    """The positional ``scenario`` and the repeatable ``--set key.path=value``."""
    p.add_argument("scenario", type=Path, help=help_text)
    add_set_argument(p)


def add_set_argument(p, what: str = "scenario") -> None:
    p.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
        help=f"override a {what} field before it is checked (repeatable; VALUE is YAML), e.g. "
             "--set limits.tcp_speed_m_s=0.15 or --set transports[0].name=first",
    )


def load_scenario_arg(args, extra: list[str] | None = None):
    """``load_scenario(args.scenario, overrides=args.overrides + extra)``."""
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.scenario import load_scenario

    overrides = [*getattr(args, "overrides", []), *(extra or [])]
    return load_scenario(args.scenario, overrides=overrides or None)


def time_window(text: str) -> tuple[float, float]:
    """An ``AT:FOR`` option (seconds) → ``(at, for)``: a fault window of a test double."""
    try:
        at, length = (float(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected AT:FOR in seconds, got {text!r}") from None
    return at, length


def hardware_scenario(args, field_flags: dict[str, str]):
    """The scenario with ``--set`` and then the shorthand flags applied (``field_flags``: option
    destination → scenario field, e.g. ``lcm_url`` → ``hardware.lcm_url``), its ``hardware``
    section validated."""
    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.link.config import hardware_config

    flags = [f"{key}={json.dumps(getattr(args, name))}" for name, key in field_flags.items()
             if getattr(args, name, None) not in (None, "")]
    scenario = load_scenario_arg(args, flags)
    hardware_config(scenario)
    return scenario


def transport_indices(arg: int | None, n: int) -> list[int]:
    """The 0-based transports selected by ``--transport`` (1-based; ``None``: all ``n``)."""
    if arg is None:
        return list(range(n))
    if not 1 <= arg <= n:
        raise CowliftError(f"--transport {arg}: the scenario has transports 1..{n}")
    return [arg - 1]


def require_writable_file(path: Path) -> Path:
    """``path`` as a file that can be written into an existing folder (checked before any work,
    so a long run is not lost to a typo in the output path)."""
    path = Path(path)
    if path.is_dir():
        raise CowliftError(f"{path}: is a directory, expected a file to write")
    if not path.parent.is_dir():
        raise CowliftError(f"{path}: folder {path.parent} does not exist")
    return path


def print_summary(s: dict) -> None:
    """The one or two lines ``cowlift run`` (simulated or ``--hardware``) prints per
    transport."""
    print(f"{s['transport']} [{s['mode']}]: {'done' if s['completed'] else 'NOT DONE'} in "
          f"{s['duration_s']:.2f} s (planned {s['planned_duration_s']:.2f} s, "
          f"×{s['duration_ratio']:.2f}); mean TCP height {s['mean_tcp_height_m']:.3f} m; "
          f"max TCP speed {s['max_tcp_speed_m_s']:.3f} m/s (limit {s['tcp_speed_limit_m_s']:.2f}); "
          f"σ mean {s['sigma_mean']:.2f}, min {s['sigma_min']:.2f}; "
          f"max tracking error {s['max_tracking_error_rad'] * 1e3:.2f} mrad; "
          f"real-time factor {s['real_time_factor']:.1f}")
    trip = s.get("protective_stop")
    if trip:
        unit = "rad" if trip["cause"] == "tracking_error" else "m/s"
        print(f"{s['transport']} [{s['mode']}]: PROTECTIVE STOP at t = {trip['t_s']:.3f} s: "
              f"{trip['cause']} ({trip['value']:.4g} {unit} > {trip['threshold']:.4g} {unit}); "
              f"stopped from the measured state in {trip['stop_duration_s']:.2f} s")


class TransportProgress:
    """A one-line bar of one transport's progress on stderr (tqdm), as the callback
    ``progress(fraction, t_s)`` of :func:`~cowlift_drake.execution.run_transport`.

    ``enabled``: ``None`` shows it only when stderr is a terminal, ``True`` always, ``False``
    never. The bar is redrawn only when the whole percentage changes (at most every chunk of the run).
    """

    def __init__(self, label: str, enabled: bool | None = None):
        self._bar = tqdm(total=100, desc=f"{label:<22}", disable=_disable(enabled),
                         bar_format="{desc} |{bar:25}| {n:3.0f}%{postfix}",
                         mininterval=0, miniters=1, leave=True, dynamic_ncols=False)
        self._last = -1

    def __call__(self, fraction: float, t_s: float) -> None:
        pct = int(100 * min(max(fraction, 0.0), 1.0))
        if pct == self._last or self._bar.disable:
            return
        self._last = pct
        self._bar.n = pct
        self._bar.set_postfix_str(f"t={t_s:5.1f} s", refresh=False)
        self._bar.refresh()

    def close(self) -> None:
        self._bar.close()


class StudyProgress:
    """``study |#####....|  37/144 runs, 2 failed  [03:12]  <run id>`` on stderr (tqdm), as the
    callback ``progress(done, total, failed, run_id)`` of
    :func:`~cowlift_drake.study.runner.run_study`.

    ``enabled``: ``None`` shows it only when stderr is a terminal, ``True`` always, ``False``
    never.
    """

    def __init__(self, enabled: bool | None = None, label: str = "study"):
        self._enabled = enabled
        self._label = label
        self._bar: tqdm | None = None

    def __call__(self, done: int, total: int, failed: int, run_id: str) -> None:
        if self._bar is None:
            self._bar = tqdm(total=total, desc=self._label, disable=_disable(self._enabled),
                             bar_format="{desc} |{bar:25}| {n:4d}/{total} done{postfix}",
                             mininterval=0, miniters=1, dynamic_ncols=False)
        if self._bar.disable:
            return
        self._bar.n = done
        el = int(self._bar.format_dict["elapsed"])
        self._bar.set_postfix_str(f"{failed} failed, {el // 60}:{el % 60:02d}  {run_id:<36}",
                                  refresh=False)
        self._bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def add_engine_arguments(p) -> None:
    """``--workers N`` (a local Dask cluster; 1 = in this process), ``--scheduler ADDRESS``
    (an existing Dask cluster) and ``--dashboard`` (:mod:`cowlift_drake.study.engine`)."""
    import os

    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                   help="worker processes of a local Dask cluster (default: min(2, CPU count); "
                        "1 = in this process)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="use the existing Dask cluster whose scheduler is at ADDRESS "
                        "(e.g. tcp://10.0.0.5:8786) instead of a local one")
    p.add_argument("--dashboard", action="store_true",
                   help="serve the Dask dashboard of the local cluster (address printed)")


def add_output_and_engine_arguments(p) -> None:
    """What ``cowlift study`` and ``cowlift sweep`` take after their file: ``--out DIR`` (the
    output folder, created or resumed) and the engine's options (:func:`add_engine_arguments`)."""
    p.add_argument("--out", type=Path, required=True, help="output folder (created; resumed)")
    add_engine_arguments(p)


def add_resume_arguments(p) -> None:
    """The options ``cowlift study`` and ``cowlift sweep`` end with: ``--retry-failed``,
    ``--progress``, ``--quiet`` and ``--set`` (fields of the base scenario)."""
    p.add_argument("--retry-failed", action="store_true", help="redo runs recorded as failed")
    p.add_argument("--progress", action="store_true",
                   help="show the progress bar even when stderr is not a terminal")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_set_argument(p, "base-scenario")


def run_on_engine(run, args, *positional, label: str = "study", **options):
    """``run(*positional, workers=, scheduler=, dashboard=, retry_failed=, progress=,
    scenario_overrides=, **options)`` from the arguments of :func:`add_output_and_engine_arguments`
    and :func:`add_resume_arguments`, with a :class:`StudyProgress` bar (``label``; off with
    ``--quiet``, forced with ``--progress``) that is closed afterwards; returns ``run``'s result."""
    bar = StudyProgress(enabled=False if args.quiet else (True if args.progress else None),
                        label=label)
    try:
        return run(*positional, workers=args.workers, scheduler=args.scheduler,
                   dashboard=args.dashboard, retry_failed=args.retry_failed, progress=bar,
                   scenario_overrides=args.overrides, **options)
    finally:
        bar.close()


def _disable(enabled: bool | None) -> bool | None:
    """tqdm's ``disable``: ``None`` = off without a terminal."""
    return None if enabled is None else not enabled
