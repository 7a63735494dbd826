"""The least-squares fit behind ``cowlift calibrate-ft``: sensor bias, mounting rotation and
payload (mass, centre of mass) from static wrist F/T readings.

Frames: W the world (z up), S the robot model's sensor frame (``ft300::ft_sensor``, its pose
``X_WS`` from the kinematics), P the physical sensor's frame, rotated by ``R_SP`` in S (the
*mounting*, ``hardware.ft300.mounting_rpy_deg``; ``R(rpy) = R_z(yaw) R_y(pitch) R_x(roll)``).
Wrenches are ``[τ; f]`` about the sensor origin, N·m and N, in the ``tool_on_sensor`` sense (a
hanging tool reads its weight, downward).

The static model (the classic gravity model of a wrist sensor), at pose k::

    f_S,k = m R_WS,kᵀ g_W                       (payload weight in S)
    f_P,k = R_SPᵀ f_S,k + b_f                   (what the physical sensor reads)
    τ_P,k = R_SPᵀ (c × f_S,k) + b_τ             (c: centre of mass in S, m)

with the bias ``b = [b_τ; b_f]`` expressed in P. A reading as it reaches the controller has
already been rotated by the mounting the bridge is configured with, ``R_c``
(``r = R_c w_P``), so ``w_P = R_cᵀ r`` first. The 13 unknowns θ = (roll, pitch, yaw, m, c, b_τ,
b_f) are found by

1. a linear start: ``f_P = A g_S + b_f`` (12 unknowns, A = m R_SPᵀ), the nearest rotation to
   A (orthogonal Procrustes: ``A = U Σ Vᵀ`` → ``R_SPᵀ = U diag(1, 1, det UVᵀ) Vᵀ``,
   ``m = tr(R_SP A)/3``), then ``R_SP τ_P = −[m g_S]ₓ c + R_SP b_τ`` (linear in c, R_SP b_τ);
2. a Gauss–Newton refinement of all of θ (:func:`scipy.optimize.least_squares`) on the
   residuals weighted by the sensor's noise (force ``σ_f``, torque ``σ_τ``).

Identifiability: the (column-normalized) Jacobian's condition number is reported; with fewer
than three clearly different gravity directions in S the mounting and the bias cannot be told
apart (a condition number above :data:`CONDITION_WARNING` is flagged). ``rotation="yaw"`` fits
only the yaw about the sensor's z axis (roll = pitch = 0), ``"none"`` no rotation.

What the controller then needs (the scenario fragment): the mounting ``R_SP`` (as rpy, degrees),
the bias in S, ``b_S = [R_SP b_τ; R_SP b_f]`` (what is left in a reading after the bridge's
rotation by the calibrated mounting), and m, c.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RollPitchYaw, RotationMatrix
from scipy.optimize import least_squares

from cowlift_drake.errors import CowliftError

#: Standard gravity in world (m/s²), z up (as the wrench compensation's).
GRAVITY_W = (0.0, 0.0, -9.81)
#: A column-normalized Jacobian condition number above this makes the fit poorly identified.
CONDITION_WARNING = 1.0e3
#: The rotation parts the fit may estimate.
ROTATION_MODES = ("rpy", "yaw", "none")
#: Names of the six wrench axes, in order.
AXES = ("tx", "ty", "tz", "fx", "fy", "fz")


class CalibrationFitError(CowliftError):
    """The readings cannot determine the unknowns (too few or too similar poses)."""


def rotation_rpy_deg(rpy_deg: Sequence[float]) -> np.ndarray:
    """``R(rpy)`` (3 × 3) of roll, pitch, yaw in degrees (Drake's ``RollPitchYaw``)."""
    return RollPitchYaw(np.radians(np.asarray(rpy_deg, float))).ToRotationMatrix().matrix()


def rotate_wrench(R: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``[R τ; R f]`` of wrenches ``w`` (… × 6)."""
    w = np.asarray(w, float)
    return np.concatenate([w[..., :3] @ R.T, w[..., 3:] @ R.T], axis=-1)


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def gravity_wrench_S(R_WS: np.ndarray, mass_kg: float, com_S_m: np.ndarray,
                     gravity_W: Sequence[float] = GRAVITY_W) -> np.ndarray:
    """The payload's gravity wrench in S at each pose (K × 6): ``f = m R_WSᵀ g``, ``τ = c × f``.
    """
    f = mass_kg * np.einsum("kji,j->ki", np.asarray(R_WS, float), np.asarray(gravity_W, float))
    return np.concatenate([np.cross(np.asarray(com_S_m, float), f), f], axis=1)


@dataclass
class FtCalibration:
    """The result of :func:`fit_calibration` (SI units; wrenches ``[τ; f]``).

    ``mounting_rpy_deg``: ``R_SP`` as roll, pitch, yaw (deg). ``bias_S``: the bias in the model's
    sensor frame (``wrench_compensation.bias``); ``bias_P`` in the physical frame.
    ``residual_rms``: RMS over the poses of the fitted model minus the mean reading, per axis
    (N·m, N). ``condition_number``: of the column-normalized Jacobian (identifiability).
    """

    mounting_rpy_deg: np.ndarray
    mass_kg: float
    com_S_m: np.ndarray
    bias_S: np.ndarray
    bias_P: np.ndarray
    residual_rms: np.ndarray
    condition_number: float
    rotation: str
    n_poses: int
    warnings: list[str] = field(default_factory=list)

    def fragment(self) -> dict:
        """The scenario fragment ``cowlift calibrate-ft`` writes (plain lists and floats)."""
        return {
            "wrench_compensation": {
                "bias": [round(float(x), 6) for x in self.bias_S],
                "payload_mass_kg": round(float(self.mass_kg), 6),
                "payload_com_m": [round(float(x), 6) for x in self.com_S_m],
            },
            "hardware": {"ft300": {
                "mounting_rpy_deg": [round(float(x), 4) for x in self.mounting_rpy_deg]}},
        }


def _model(theta: np.ndarray, g_S: np.ndarray, rotation: str) -> np.ndarray:
    """Predicted physical readings (K × 6) for parameters θ (module docstring)."""
    R_SP = _mount(theta, rotation)
    m, c, b_t, b_f = theta[3], theta[4:7], theta[7:10], theta[10:13]
    f_S = m * g_S
    tau_S = np.cross(c, f_S)
    return np.concatenate([tau_S @ R_SP + b_t, f_S @ R_SP + b_f], axis=1)


def _mount(theta: np.ndarray, rotation: str) -> np.ndarray:
    if rotation == "none":
        return np.eye(3)
    rpy = theta[:3] if rotation == "rpy" else np.array([0.0, 0.0, theta[2]])
    return RollPitchYaw(rpy).ToRotationMatrix().matrix()


def _initial_guess(g_S: np.ndarray, w_P: np.ndarray, rotation: str) -> np.ndarray:
    # Row (k, i): f_P,k,i = Σ_j A_ij g_S,k,j + b_f,i, with A row-major in x[:9].
    A_f = np.vstack([np.hstack([np.kron(np.eye(3), g[None, :]), np.eye(3)]) for g in g_S])
    x, *_ = np.linalg.lstsq(A_f, w_P[:, 3:].reshape(-1), rcond=None)
    A = x[:9].reshape(3, 3)   # f_P ≈ A g_S: A = m R_SPᵀ
    U, _, Vt = np.linalg.svd(A)
    D = np.diag([1.0, 1.0, np.linalg.det(U @ Vt)])
    R_PS = U @ D @ Vt
    m = float(np.trace(R_PS.T @ A) / 3.0)
    R_SP = R_PS.T if rotation != "none" else np.eye(3)
    rpy = RollPitchYaw(RotationMatrix(R_SP)).vector() if rotation != "none" else np.zeros(3)
    if rotation == "yaw":
        rpy = np.array([0.0, 0.0, rpy[2]])
        R_SP = RollPitchYaw(rpy).ToRotationMatrix().matrix()
    b_f = np.mean(w_P[:, 3:] - (m * g_S) @ R_SP, axis=0)
    # R_SP τ_P = −[m g_S]ₓ c + R_SP b_τ, linear in (c, R_SP b_τ).
    A_t = np.vstack([np.hstack([-_skew(m * g), np.eye(3)]) for g in g_S])
    y, *_ = np.linalg.lstsq(A_t, (w_P[:, :3] @ R_SP.T).reshape(-1), rcond=None)
    return np.concatenate([rpy, [m], y[:3], R_SP.T @ y[3:], b_f])


def fit_calibration(
    R_WS: Sequence[np.ndarray] | np.ndarray,
    readings: Sequence[Sequence[float]] | np.ndarray,
    *,
    applied_rpy_deg: Sequence[float] = (0.0, 0.0, 0.0),
    rotation: str = "rpy",
    force_noise_N: float = 0.1,
    torque_noise_Nm: float = 0.005,
    gravity_W: Sequence[float] = GRAVITY_W,
) -> FtCalibration:
    """Fit bias, mounting and payload from static readings (module docstring for the model).

    ``R_WS`` (K × 3 × 3): the model sensor frame's orientation at each pose; ``readings``
    (K × 6): the mean reading at each pose as the controller received it, i.e. already rotated
    by ``applied_rpy_deg`` (the bridge's configured mounting; 0 in the simulated station unless
    the scenario sets it). ``force_noise_N``/``torque_noise_Nm`` weight the residuals (the noise
    of one mean reading). Raises :class:`CalibrationFitError` for fewer than 4 poses, a
    rank-deficient pose set or a non-positive mass.
    """
    if rotation not in ROTATION_MODES:
        raise CalibrationFitError(f"rotation: expected one of {ROTATION_MODES}, got {rotation!r}")
    R_WS = np.asarray(R_WS, float)
    r = np.asarray(readings, float)
    if R_WS.ndim != 3 or R_WS.shape[1:] != (3, 3) or r.shape != (len(R_WS), 6):
        raise CalibrationFitError(
            f"expected K rotations (K × 3 × 3) and K readings (K × 6), got {R_WS.shape} and "
            f"{r.shape}")
    if len(R_WS) < 4:
        raise CalibrationFitError(
            f"need at least 4 static poses (13 unknowns, 6 equations each and a rotation "
            f"fit from the gravity directions), got {len(R_WS)}")
    if not np.all(np.isfinite(r)):
        raise CalibrationFitError("a reading is not finite (a sensor fault during a pose?)")
    w_P = rotate_wrench(rotation_rpy_deg(applied_rpy_deg).T, r)
    g = np.asarray(gravity_W, float)
    g_S = np.einsum("kji,j->ki", R_WS, g)
    spread = np.linalg.svd(g_S - g_S.mean(axis=0), compute_uv=False) / np.linalg.norm(g)
    if spread[1] < 0.05:
        raise CalibrationFitError(
            "the poses do not tilt the sensor enough: the gravity directions in the sensor "
            "frame must span at least a plane (use poses tilted by ≥ 20° about two axes)")
    theta0 = _initial_guess(g_S, w_P, rotation)
    scale = np.array([torque_noise_Nm] * 3 + [force_noise_N] * 3)
    free = {"rpy": np.arange(13), "yaw": np.arange(2, 13), "none": np.arange(3, 13)}[rotation]

    def residual(x: np.ndarray) -> np.ndarray:
        theta = theta0.copy()
        theta[free] = x
        return ((_model(theta, g_S, rotation) - w_P) / scale).reshape(-1)

    sol = least_squares(residual, theta0[free], method="lm", xtol=1e-12, ftol=1e-12)
    theta = theta0.copy()
    theta[free] = sol.x
    J = sol.jac
    norms = np.linalg.norm(J, axis=0)
    sv = np.linalg.svd(J / np.where(norms > 0, norms, 1.0), compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    m = float(theta[3])
    if not m > 0:
        raise CalibrationFitError(f"the fitted payload mass {m:.4g} kg is not positive")
    R_SP = _mount(theta, rotation)
    rpy = RollPitchYaw(RotationMatrix(R_SP)).vector()
    resid = _model(theta, g_S, rotation) - w_P
    warnings = []
    if cond > CONDITION_WARNING or spread[2] < 0.05:
        warnings.append(
            f"poorly identified (condition number {cond:.3g}, gravity spread "
            f"{spread.round(3).tolist()}): add poses that tilt the sensor about another axis")
    bias_P = theta[7:13]
    return FtCalibration(
        mounting_rpy_deg=np.degrees(rpy), mass_kg=m, com_S_m=theta[4:7].copy(),
        bias_S=rotate_wrench(R_SP, bias_P), bias_P=bias_P.copy(),
        residual_rms=np.sqrt(np.mean(resid**2, axis=0)), condition_number=cond,
        rotation=rotation, n_poses=len(R_WS), warnings=warnings)


def check_residuals(R_WS: np.ndarray, readings: np.ndarray, *, bias_S: Sequence[float],
                    mass_kg: float, com_S_m: Sequence[float],
                    gravity_W: Sequence[float] = GRAVITY_W) -> np.ndarray:
    """What the wrench compensation leaves of static readings (K × 6), per pose:
    ``r_k − b_S − [c × f_S,k; f_S,k]``, ``f_S,k = m R_WS,kᵀ g`` — zero, up to noise, for a
    correct calibration (the readings as received, after the bridge's mounting rotation)."""
    return (np.asarray(readings, float) - np.asarray(bias_S, float)
            - gravity_wrench_S(R_WS, mass_kg, np.asarray(com_S_m, float), gravity_W))
