"""The steps of a transport with the gripper, one sequence for both stations: **grasp** at the
pick, **carry**, **release** at the place.

:func:`grasp_carry_release` is what ``cowlift run --hardware --gripper``
(:func:`cowlift_drake.link.run.run_gripper_transport`, with
:class:`~cowlift_drake.link.gripper.GripperLink`) and the simulated station
(:func:`cowlift_drake.execution.run_transport` with ``station.grasp: constraint``, with
:class:`~cowlift_drake.station.simulated_gripper_steps.SimulatedGripperSteps`) both run:

1. ``gripper.grasp()`` (close; the answer is the status that
   :func:`~cowlift_drake.link.gripper_protocol.grasp_done` accepts). No object: the
   fingers are opened again (``gripper.release()``) and
   :class:`~cowlift_drake.link.gripper_protocol.GraspRefused` is raised: the carry never
   starts, the robot does not move.
2. ``carry()`` (the closed loop along the checked plan); a carry that did not complete is not
   followed by a release (the part stays held).
3. ``gripper.release()`` (open fully).

A grasp or release that fails (the gripper's :class:`~cowlift_drake.errors.CowliftError`, e.g.
the bridge reports a lost activation) is recorded as a step ``"<kind>: failed: <cause>"`` and
re-raised: nothing after it runs (the robot is not moved on, the part is not assumed released).

``gripper`` is anything with ``grasp()`` and ``release()`` returning a step result with
``state`` (a :class:`~cowlift_drake.link.gripper_protocol.GripperState`),
``object_detected`` and ``duration_s``; ``step(kind, detail)`` records and prints one line per
step (the caller stamps it with its clock: wall time on hardware, simulated time in simulation).
"""

from __future__ import annotations

from collections.abc import Callable

from cowlift_drake.errors import CowliftError
from cowlift_drake.link.gripper_protocol import GraspRefused


def _attempt(kind: str, action, step: Callable[[str, str], None], after: str = ""):
    """``action()``; a :class:`CowliftError` is recorded as a failed step, then re-raised."""
    try:
        return action()
    except GraspRefused:
        raise
    except CowliftError as exc:
        step(kind, f"failed: {exc}{after}")
        raise


def grasp_carry_release(gripper, carry: Callable[[], object], step: Callable[[str, str], None],
                        *, name: str, mode: str, nominal_s: float, refusal_hint: str = ""):
    """Run the three steps (module docstring); return ``carry()``'s run. ``refusal_hint`` is
    appended to the refusal's message (e.g. the simulated part's width)."""
    grasp = _attempt("grasp", gripper.grasp, step)
    if not grasp.object_detected:
        step("grasp", f"no object (fingers closed to {grasp.state.opening_mm:.1f} mm)")
        opened = gripper.release()   # ready for the next attempt
        step("release", f"opened to {opened.state.opening_mm:.1f} mm after the failed grasp")
        raise GraspRefused(
            f"transport {name!r}: the grasp at the pick reported no object (the fingers closed "
            f"to {grasp.state.opening_mm:.1f} mm{refusal_hint}); refusing to move it")
    step("grasp", f"object held at {grasp.state.opening_mm:.1f} mm, {grasp.state.force_N:.0f} N "
         f"({grasp.duration_s:.2f} s)")
    step("carry", f"{mode} along the checked plan ({nominal_s:.2f} s nominal)")
    run = carry()
    if not run.completed:
        reason = getattr(run, "end_reason", "")
        step("release", "skipped: the carry did not complete" + (f" ({reason})" if reason else "")
             + "; the part stays held")
        return run
    step("carry", f"completed in {run.duration_s:.2f} s")
    release = _attempt("release", gripper.release, step, "; the part may still be held")
    step("release", f"opened to {release.state.opening_mm:.1f} mm ({release.duration_s:.2f} s)")
    return run
