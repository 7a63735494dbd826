"""The return to the pick between two transports of a ``cowlift session --hardware``.

After a transport the robot stands at the place (or, after an interruption, wherever it
stopped); the next transport starts at the pick, and ``run --hardware`` refuses to start
elsewhere (``hardware.start_tolerance_rad``). The return is a motion like every other one of
the project, never a direct jump:

1. **planned** from the measured joint positions q_m (one status message of the bridge) to the
   transport's start q_0 with BiTRRT (:func:`~cowlift_drake.planning.ompl_setup.plan_bitrrt`,
   the scene's collision checker, the joint limits, ``seed`` = the session's seed),
2. **re-timed** within the joint and TCP speed and acceleration limits (TOPPRA with the planner's
   margin, :meth:`~cowlift_drake.planning.transport.TransportPlanner.finish`) and
   **collision-checked** densely along the timed trajectory; a refused plan (no path within the
   planner's time limit, q_m in collision or outside the limits, a colliding timed path) raises
   :class:`ReturnRefused` and nothing moves,
3. **executed** through the hardware path of the transports
   (:func:`~cowlift_drake.link.run.run_hardware_transport`: the watchdog, the σ gate, the
   protective stop, the start check, the outbox) in the unscaled mode :data:`RETURN_MODE`.

σ during the return: nobody holds the part, so the partner's force does not scale the speed.
The mode is unscaled: the σ applied is the gate's output for σ_in ≡ 1, i.e. the start ramp of
every hardware run (0 → 1 at 2.5 /s, 0.4 s) and then 1: the plan's own timing, which is within
the limits; the
force-projection sigmoid still runs on the compensated wrench and its σ and ρ are logged and
streamed (``cowlift-robot``) but drive nothing; the gate still holds σ = 0 while the watchdog
reports a fault and ramps back up after it; the protective stop still trips on the measured
motion (TCP cap, tracking error, overspeed). A return that does not complete (protective stop,
a lost stream, Ctrl-C) leaves the robot short of the pick: the transport does not start.
"""

from __future__ import annotations

import time

import numpy as np

from cowlift_drake.errors import PlanningError
from cowlift_drake.lab.protocol import SessionError
from cowlift_drake.link.run import run_hardware_transport
from cowlift_drake.planning.ompl_setup import BiTRRTConfig, plan_bitrrt
from cowlift_drake.planning.transport import PlannedTransport, TransportPlanner, TransportQuery

#: The mode the return runs in: BiTRRT's path at its nominal timing (σ ≡ 1, unscaled).
RETURN_MODE = "bitrrt"


class ReturnRefused(SessionError):
    """No collision-free return to the pick was found (nothing moved)."""


def plan_return(planner: TransportPlanner, q_from: np.ndarray, index: int, *,
                seed: int | None = None, bitrrt_config=None) -> PlannedTransport:
    """Plan, time and check the motion from ``q_from`` (rad, the measured position) to the
    start of transport ``index`` (0-based), steps 1–2 of the module docstring. The result's
    query is named ``return_to_<transport>``.

    Raises:
        ReturnRefused: no collision-free path (the message names the transport, the robot's
            position in degrees and the planner's reason).
    """
    import dataclasses


    target = planner.query(index)
    q_from = np.asarray(q_from, float).ravel()
    query = TransportQuery(index=index, name=f"return_to_{target.name}", q_start=q_from,
                           q_goal=target.q_start)
    config = dataclasses.replace(bitrrt_config or BiTRRTConfig())
    if seed is not None:
        config.seed = seed
    t0 = time.perf_counter()
    where = np.round(np.degrees(q_from), 1).tolist()
    try:
        result = plan_bitrrt(planner.checker, q_from, target.q_start,
                             lower=planner.plant.GetPositionLowerLimits(),
                             upper=planner.plant.GetPositionUpperLimits(), config=config)
        return planner.finish(query, "bitrrt", np.asarray(result.path), t0,
                              {"bitrrt": result})
    except PlanningError as exc:
        raise ReturnRefused(
            f"no collision-free return from the robot's position {where}° to the start of "
            f"transport {target.name!r} (BiTRRT: {exc}); nothing moved: bring the robot to the pick "
            "(hand-guiding or the teach pendant) and resume the session") from None


def run_return(scenario, planned: PlannedTransport, *, robot_stream=None):
    """Execute a planned return on the robot bridge (step 3 of the module docstring); the
    :class:`~cowlift_drake.link.run.HardwareRun` (``completed`` False: the robot did not
    reach the pick)."""

    return run_hardware_transport(scenario, planned, RETURN_MODE, robot_stream=robot_stream)
