"""The world path of a plant frame along a joint trajectory (forward kinematics, sampled).

:class:`~cowlift_drake.systems.scaled_trajectory.ScaledTrajectorySource` (``tcp_path``) and
:class:`~cowlift_drake.systems.partner.human.SimulatedHuman` (``handle_path``) need the TCP's and the
part handle's position ``p(s)`` as functions of the robot trajectory's nominal time; this builds
them once, before execution.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame, JacobianWrtVariable, ModelInstanceIndex
from pydrake.systems.framework import Context
from pydrake.trajectories import PiecewisePolynomial, Trajectory

from cowlift_drake.errors import CowliftError
from cowlift_drake.systems._path_util import NominalPath


def frame_position_path(
    plant: MultibodyPlant,
    frame: Frame,
    trajectory: Trajectory,
    *,
    model_instance: ModelInstanceIndex | None = None,
    plant_context: Context | None = None,
    p_FoP_F: Sequence[float] = (0.0, 0.0, 0.0),
    sample_period_s: float = 0.01,
) -> PiecewisePolynomial:
    """``p_WP(t)``: the world position of point P of ``frame`` along ``trajectory`` q(t).

    Samples forward kinematics every ``sample_period_s`` (and at both ends) and returns a cubic
    spline with continuous second derivatives through the samples, with end velocities
    ``J_v(q) q̇`` from the translational Jacobian, on the trajectory's own time axis. ``q`` are the
    positions of ``model_instance`` (all plant positions if ``None``); other positions keep their
    values in ``plant_context`` (default context if ``None``). Interpolation error is
    ``O(Δt⁴)``: below 1e-6 m for a robot moving at TCP speeds ≤ 0.25 m/s sampled at 0.01 s.
    """
    if not (math.isfinite(sample_period_s) and sample_period_s > 0):
        raise CowliftError(f"frame_position_path: sample_period_s must be > 0, got "
                           f"{sample_period_s!r}")
    n_q = plant.num_positions() if model_instance is None else plant.num_positions(model_instance)
    path = NominalPath(trajectory, "frame_position_path trajectory", rows=n_q)
    context = plant.CreateDefaultContext() if plant_context is None else plant_context.Clone()
    p_FoP_F = np.asarray(p_FoP_F, dtype=float).reshape(3)
    world = plant.world_frame()

    def set_q(q: np.ndarray) -> None:
        if model_instance is None:
            plant.SetPositions(context, q)
        else:
            plant.SetPositions(context, model_instance, q)

    def position(s: float) -> np.ndarray:
        set_q(path.value(s))
        return plant.CalcPointsPositions(context, frame, p_FoP_F, world)[:, 0]

    def velocity(s: float) -> np.ndarray:
        set_q(path.value(s))
        J = plant.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kQDot, frame, p_FoP_F, world, world
        )
        qdot = path.derivative(s)
        if model_instance is not None:
            full = np.zeros(plant.num_positions())
            plant.SetPositionsInArray(model_instance, qdot, full)
            qdot = full
        return J @ qdot

    n = max(math.ceil(path.duration_s / sample_period_s), 3)
    s_grid = np.linspace(0.0, path.duration_s, n + 1)
    samples = np.column_stack([position(s) for s in s_grid])
    return PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
        s_grid + path.t0, samples, velocity(0.0), velocity(path.duration_s)
    )
