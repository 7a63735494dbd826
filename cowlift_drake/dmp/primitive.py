r"""Joint-space discrete Dynamic Movement Primitive (DMP) learned from one demonstration.

numpy/scipy only (no Drake). One DMP drives ``n`` joints that share the canonical system.

Equations (paper eqs. 1–6, with the usual temporal scaling ``τ`` in seconds)
----------------------------------------------------------------------------
Canonical system (phase), decaying from ``x(0) = 1``; in open loop it is analytic::

    τ ẋ = −α_x x            ⇒   x(t) = exp(−α_x t / τ)

Gaussian basis in phase, centres equally spaced in *time* over ``[0, τ]``::

    ψ_i(x) = exp(−h_i (x − c_i)²),   c_i = exp(−α_x (i − 1)/(N − 1)),  i = 1..N
    h_i = 1 / (c_{i+1} − c_i)²  (i < N),   h_N = h_{N−1}

Transformation system per joint (``y`` in rad, ``t`` in s)::

    τ² ÿ = α_y (β_y (g − y) − τ ẏ) + F(x)

with the forcing term ``F`` of one of two formulations (``formulation=``), where
``φ(x) = Σψ_i(x̄) w_i / Σψ_i(x̄)`` with ``x̄ = max(x, c_N)`` (past ``t = τ`` the basis mix is held
at its last value instead of jumping to ``w_N``):

``"paper"`` (eq. 2 of the paper, Ijspeert 2002 [1]_)::

    F(x) = φ(x) · x (g − y0)

``"robust"`` (Hoffmann/Pastor 2009 [3]_ [4]_, as in Ijspeert et al. 2013 [2]_)::

    F(x) = −α_y β_y (g − y0) x + α_y β_y φ(x) · x

**The default is ``"robust"``.** The paper's ``(g − y0)`` factor rescales the learned shape by
``(g' − y0')/(g − y0)`` at generation time: a joint whose demonstration barely moves (``g ≈ y0``,
typical for wrist joints in a transport) gets a huge factor, and a new goal on the other side of the
start mirrors the shape. The robust form adds the shape *as an offset*: a rollout with new start and
goal is exactly ``y(t) = y_demo(t) + Δg − (Δg − Δy0) z(t)`` where ``z`` is the phase filtered by
the transformation system (``z(0) = 1``, ``z → 0``), so the bump keeps its size and sign. Its price:
it approaches a moved goal with the phase, so at ``t = τ`` (``x = 0.01``) a residual of about
``2.5 % · |Δg − Δy0|`` remains with the default gains; roll out to about ``2 τ`` (``t_end_s``,
:meth:`Dmp.settle_time_s`) to be within ``0.03 %``. For the demonstration's own start and goal
both formulations give the same trajectory.

Learning (eq. 5, 6)
-------------------
The demonstration ``(t_k, q_k)`` is smoothed and differentiated with a cubic smoothing spline
(:func:`demo_derivatives`); ``g`` and ``y0`` are the smoothed end samples, ``τ`` its duration, and::

    f_d = τ² ÿ_d − α_y (β_y (g − y_d) − τ ẏ_d)                          (eq. 5)

The regression target and the regressor ``s`` are ``f_d`` and ``x (g − y0)`` ("paper"), or
``f_d / (α_y β_y) + (g − y0) x`` and ``x`` ("robust"). Two solvers (``regression=``):

``"least_squares"`` (default): all weights jointly minimize ``Σ_k q_k (target_k − s_k φ_k)²``
(``q_k`` the trapezoid time weights of the samples) with the last sample matched exactly, so a
demonstration ending at rest gives a DMP that stays on its goal after ``τ``. Same model as the
paper, and the accurate one: on the 6-DoF, 10 s, 2000-sample, 50-basis reproduction benchmark its
RMSE is about 1.5e-6 rad.

``"lwr"``: the paper's locally weighted regression (eq. 6), each weight fitted alone::

    w_i = Σ_k q_k ψ_i(x_k) s_k target_k / Σ_k q_k ψ_i(x_k) s_k²

Each weight is a kernel-weighted average, which smooths the forcing term over the kernel width
(bias ≈ σ² f''): about 2.5e-3 rad RMSE on the same benchmark (3.4e-4 at best with 32× narrower
kernels), fine for a path that is re-timed but not for a 1.5e-4 rad reproduction.

Rollout
-------
In open loop ``F(t)`` is known on any time grid, and the transformation system is linear and
time-invariant per joint. :meth:`Dmp.rollout` integrates it with the exact first-order-hold (ramp-
invariant) discretization ``X_{k+1} = Φ X_k + Γ₁ u_k + Γ₂ (u_{k+1} − u_k)``, ``X = (y − g, ẏ)``,
``u = F/τ²``. On a uniform grid this recursion is a 2nd-order IIR filter run by
``scipy.signal.lfilter`` over all joints at once; on an uneven grid a per-step loop is used.
The only discretization error is the linear interpolation of ``F`` between samples,
``≈ Δt²/12 · |ÿ|`` (below 1e-7 rad at 1 kHz). :meth:`Dmp.step` applies the same update for one
step (for a Drake discrete-state system); :meth:`Dmp.acceleration` gives ``ÿ`` for a
continuous-state one.

References
----------
.. [1] A. J. Ijspeert, J. Nakanishi, S. Schaal, "Movement imitation with nonlinear dynamical
   systems in humanoid robots," IEEE ICRA 2002, pp. 1398–1403. doi:10.1109/ROBOT.2002.1014739
.. [2] A. J. Ijspeert, J. Nakanishi, H. Hoffmann, P. Pastor, S. Schaal, "Dynamical Movement
   Primitives: Learning Attractor Models for Motor Behaviors," Neural Computation 25(2),
   pp. 328–373, 2013. doi:10.1162/NECO_a_00393
.. [3] P. Pastor, H. Hoffmann, T. Asfour, S. Schaal, "Learning and generalization of motor
   skills by learning from demonstration," IEEE ICRA 2009, pp. 763–768.
   doi:10.1109/ROBOT.2009.5152385
.. [4] H. Hoffmann, P. Pastor, D.-H. Park, S. Schaal, "Biologically-inspired dynamical systems
   for movement generation: automatic real-time goal adaptation and obstacle avoidance,"
   IEEE ICRA 2009, pp. 2587–2592. doi:10.1109/ROBOT.2009.5152423
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.linalg import solveh_banded
from scipy.signal import lfilter

from cowlift_drake.errors import DemoError, DmpError
from cowlift_drake.fileio import atomic_open

__all__ = [
    "DEFAULT_ALPHA_Y",
    "DEFAULT_PHASE_END",
    "DEFAULT_SMOOTHING_FRACTION",
    "DEFAULT_SMOOTHING_WINDOW_S",
    "FILE_FORMAT",
    "FILE_VERSION",
    "FORMULATIONS",
    "REGRESSIONS",
    "Dmp",
    "DmpRollout",
    "DmpState",
    "basis_centers_widths",
    "demo_derivatives",
    "foh_matrices",
    "phase",
]

#: Formulations of the forcing term, see the module docstring. The first is the default.
FORMULATIONS: tuple[str, ...] = ("robust", "paper")
#: Weight solvers, see the module docstring. The first is the default.
REGRESSIONS: tuple[str, ...] = ("least_squares", "lwr")
#: Default spring gain ``α_y`` (1/s² in normalized time); ``β_y`` defaults to ``α_y / 4``
#: (critical damping).
DEFAULT_ALPHA_Y = 25.0
#: Phase reached at ``t = τ`` with the default ``α_x = −ln(DEFAULT_PHASE_END)``.
DEFAULT_PHASE_END = 0.01
#: Default smoothing window of the demonstration (s), capped at
#: :data:`DEFAULT_SMOOTHING_FRACTION` of its duration. The cubic smoothing spline halves the
#: amplitude of components with a period of this length and passes slower ones (gain
#: ``1 / (1 + (window · f)⁴)`` at frequency ``f`` in Hz). 0.1 s keeps everything a 50-basis DMP of a
#: multi-second motion can represent (bias ≈ 1e-6 rad on a smooth 10 s demo) and removes encoder
#: and hand-tremor noise above 10 Hz; 0 interpolates the samples (no smoothing).
DEFAULT_SMOOTHING_WINDOW_S = 0.1
#: Cap of the default smoothing window as a fraction of the demonstration duration.
DEFAULT_SMOOTHING_FRACTION = 0.01
#: Tag and version written into saved DMP files.
FILE_FORMAT = "cowlift_dmp"
FILE_VERSION = 1

_MIN_SPLINE_SAMPLES = 3
#: Samples per block when evaluating the basis (see ``_basis_mix``).
_BLOCK = 1024
#: A joint whose ``|g − y0|`` is below this (rad) cannot be fitted with the paper's formulation.
_PAPER_MIN_SPAN_RAD = 1e-9


# --------------------------------------------------------------------------------------------
# Small helpers
# --------------------------------------------------------------------------------------------
def _positive_float(value: Any, name: str) -> float:
    """Return ``value`` as a finite float > 0 or raise :class:`DmpError` naming ``name``."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise DmpError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(out) or out <= 0.0:
        raise DmpError(f"{name} must be finite and > 0, got {out!r}")
    return out


def _joint_vector(value: Any, n_joints: int, name: str, joint_names: tuple[str, ...]) -> np.ndarray:
    """Return ``value`` as a finite float vector of length ``n_joints`` or raise DmpError."""
    try:
        vec = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise DmpError(f"{name} must be a vector of {n_joints} numbers, got {value!r}") from None
    if vec.shape != (n_joints,):
        raise DmpError(
            f"{name} has {vec.size} joint values but the DMP has {n_joints} joints "
            f"({', '.join(joint_names)})"
        )
    bad = np.flatnonzero(~np.isfinite(vec))
    if bad.size:
        i = int(bad[0])
        raise DmpError(
            f"{name}[{i}] (joint '{joint_names[i]}') is {float(vec[i])!r}; must be finite"
        )
    return vec


def _readonly(array: np.ndarray) -> np.ndarray:
    out = np.array(array, dtype=float)
    out.setflags(write=False)
    return out


def phase(t_s: np.ndarray | float, tau_s: float, alpha_x: float) -> np.ndarray:
    """Canonical system in closed form, ``x(t) = exp(−α_x t / τ)`` (``t_s``, ``tau_s`` in s)."""
    return np.exp(-alpha_x * np.asarray(t_s, dtype=float) / tau_s)


def basis_centers_widths(n_basis: int, alpha_x: float) -> tuple[np.ndarray, np.ndarray]:
    """Centres ``c_i = exp(−α_x (i−1)/(N−1))`` and widths ``h_i = 1/(c_{i+1} − c_i)²``, ``h_N =
    h_{N−1}`` of the ``N = n_basis`` Gaussians ``ψ_i(x) = exp(−h_i (x − c_i)²)``.

    The centres are the phase values at ``N`` equally spaced times over ``[0, τ]``.
    """
    if isinstance(n_basis, bool) or not isinstance(n_basis, (int, np.integer)):
        raise DmpError(f"n_basis must be an integer >= 2, got {n_basis!r}")
    if n_basis < 2:
        raise DmpError(f"n_basis must be >= 2 (the widths use neighbouring centres), got {n_basis}")
    alpha_x = _positive_float(alpha_x, "alpha_x")
    centers = np.exp(-alpha_x * np.arange(n_basis) / (n_basis - 1))
    widths = np.empty(n_basis)
    widths[:-1] = 1.0 / np.diff(centers) ** 2
    widths[-1] = widths[-2]
    return centers, widths


def _shifted_exponents(x: np.ndarray, centers: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """``−h_i (x_k − c_i)² − max_j(−h_j (x_k − c_j)²)`` clipped at −80, as a (K, N) array.

    The largest exponent of a row is at one of the two centres bracketing ``x_k`` (the basis
    beyond them is at most −1 by the width rule), so the shift is found without a row maximum;
    the shift keeps the normalized basis free of underflow far past ``τ``, and the clip (a
    relative weight below 1e-34) keeps ``exp`` off its slow subnormal path.
    """
    e = np.subtract.outer(x, centers)
    e *= e
    e *= -widths
    i = np.searchsorted(-centers, -x) - 1
    np.clip(i, 0, centers.size - 2, out=i)
    rows = np.arange(x.size)
    shift = np.maximum(e[rows, i], e[rows, i + 1])
    e -= shift[:, None]
    np.maximum(e, -80.0, out=e)
    return e


def _normalized_basis(x: np.ndarray, centers: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """``ψ_i(x_k) / Σ_j ψ_j(x_k)`` as a (K, N) array, computed without underflow."""
    e = _shifted_exponents(x, centers, widths)
    np.exp(e, out=e)
    e /= e.sum(axis=1, keepdims=True)
    return e


def _basis_mix(
    x: np.ndarray, centers: np.ndarray, widths: np.ndarray, weights: np.ndarray
) -> np.ndarray:
    """``Σ_i ψ_i(x_k) w_i / Σ_i ψ_i(x_k)`` for all joints, (K, n).

    Evaluated in blocks of :data:`_BLOCK` samples: each block's (block, N) temporaries stay in
    cache, and the small matrix product stays on one BLAS thread (2–3× faster on a busy machine).
    """
    out = np.empty((x.size, weights.shape[1]))
    for start in range(0, x.size, _BLOCK):
        stop = min(start + _BLOCK, x.size)
        e = _shifted_exponents(x[start:stop], centers, widths)
        np.exp(e, out=e)
        block = out[start:stop]
        np.matmul(e, weights, out=block)
        block /= e.sum(axis=1)[:, None]
    return out


def _raw_basis(x: np.ndarray, centers: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """``ψ_i(x_k)`` as a (K, N) array."""
    e = np.subtract.outer(x, centers)
    e *= e
    e *= -widths
    np.exp(e, out=e)
    return e


def _parse_fit_info(text: str, source: Path) -> dict[str, Any]:
    try:
        info = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DmpError(f"{source}: 'fit_info' is not valid JSON ({exc})") from None
    if not isinstance(info, dict):
        raise DmpError(f"{source}: 'fit_info' must be a JSON object")
    return info


def _trapezoid_weights(t: np.ndarray) -> np.ndarray:
    """Quadrature weights ``q_k`` with ``Σ q_k f(t_k) ≈ ∫ f dt`` (trapezoid rule), in s."""
    dt = np.diff(t)
    q = np.zeros_like(t)
    q[:-1] += 0.5 * dt
    q[1:] += 0.5 * dt
    return q


def _end_constrained_lstsq(
    basis: np.ndarray, x: np.ndarray, target: np.ndarray, sqrt_q: np.ndarray
) -> np.ndarray:
    """Weights minimizing ``Σ_k q_k (target_k − x_k Σ_i ψ̄_i(x_k) w_i)²`` subject to matching the
    last sample exactly, ``x_K ψ̄(x_K)·w = target_K`` (all joints at once).

    The constraint pins the forcing term at ``t = τ``; past ``τ`` the basis is held at its last
    value (see ``Dmp._forcing``), so a demonstration that ends at rest gives a DMP that stays at
    its goal instead of drifting by the fit error of the last, weakly determined weights.
    Solved through the Jacobi-scaled normal equations and their KKT system (N + 1 unknowns):
    small dense products and one small solve, which stay fast on a busy machine where a
    multi-threaded SVD of the (K, N) design does not.
    """
    design = basis * (x * sqrt_q)[:, None]
    gram = design.T @ design
    proj = design.T @ (target * sqrt_q[:, None])
    diag = np.diag(gram)
    empty = np.flatnonzero(diag <= 0.0)
    if empty.size:
        raise DmpError(f"basis function {int(empty[0])} has no weight on any demo sample")
    scale = 1.0 / np.sqrt(diag)
    n_basis = scale.size
    row = basis[-1] * x[-1] * scale
    row_norm = float(np.linalg.norm(row))
    kkt = np.zeros((n_basis + 1, n_basis + 1))
    kkt[:n_basis, :n_basis] = gram * np.outer(scale, scale)
    kkt[n_basis, :n_basis] = kkt[:n_basis, n_basis] = row / row_norm
    rhs = np.vstack([proj * scale[:, None], target[-1][None, :] / row_norm])
    try:
        solution = np.linalg.solve(kkt, rhs)
    except np.linalg.LinAlgError:
        raise DmpError(
            "the least-squares fit is singular: use fewer basis functions or a denser demo"
        ) from None
    return solution[:n_basis] * scale[:, None]


# --------------------------------------------------------------------------------------------
# Demonstration derivatives
# --------------------------------------------------------------------------------------------
def demo_derivatives(
    t_s: np.ndarray, q: np.ndarray, smoothing_window_s: float = DEFAULT_SMOOTHING_WINDOW_S
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Smoothed positions, velocities and accelerations of a demonstration at its time stamps.

    Fits, per joint, the natural cubic spline ``s`` minimizing (Reinsch 1967)::

        Σ_k q_k (q_k − s(t_k))² + λ ∫ s''(t)² dt,     λ = (smoothing_window_s / 2π)⁴

    with trapezoid weights ``q_k`` (s), so the smoothing does not depend on the sampling rate and
    uneven time stamps are handled exactly. Its frequency response is ``1 / (1 + λ ω⁴)``: the
    amplitude of a component whose period equals the window is halved. ``smoothing_window_s = 0``
    interpolates the samples. Returns ``(y, ẏ, ÿ)`` evaluated at ``t_s``, each ``(N, n)``.

    Cost: one pentadiagonal solve for all joints, O(N n). Time stamps must strictly increase
    (validate with :func:`cowlift_drake.dmp.demo.validate_demo` first).
    """
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(q, dtype=float)
    if y.ndim == 1:
        y = y[:, None]
    n = t.size
    if n < _MIN_SPLINE_SAMPLES:
        raise DemoError(
            f"demo has {n} samples; at least {_MIN_SPLINE_SAMPLES} are needed for derivatives"
        )
    window = float(smoothing_window_s)
    if not math.isfinite(window) or window < 0.0:
        raise DmpError(f"smoothing_window_s must be finite and >= 0, got {smoothing_window_s!r}")
    lam = (window / (2.0 * math.pi)) ** 4
    h = np.diff(t)  # (n-1,)
    # Q (n × n-2): column j has 1/h_j, −1/h_j − 1/h_{j+1}, 1/h_{j+1} at rows j, j+1, j+2.
    a = 1.0 / h[:-1]
    c = 1.0 / h[1:]
    b = -a - c
    d = lam / _trapezoid_weights(t)  # λ W⁻¹ diagonal
    m = n - 2
    ab = np.zeros((3, m))  # upper banded form: ab[2] diag, ab[1] 1st super, ab[0] 2nd super
    ab[2] = (h[:-1] + h[1:]) / 3.0 + d[:-2] * a * a + d[1:-1] * b * b + d[2:] * c * c
    ab[1, 1:] = h[1:-1] / 6.0 + d[1:-2] * b[:-1] * a[1:] + d[2:-1] * c[:-1] * b[1:]
    ab[0, 2:] = d[2:-2] * c[:-2] * a[2:]
    rhs = a[:, None] * y[:-2] + b[:, None] * y[1:-1] + c[:, None] * y[2:]  # Qᵀ y
    gamma_in = solveh_banded(ab, rhs, lower=False, check_finite=False)
    q_gamma = np.zeros_like(y)
    q_gamma[:-2] += a[:, None] * gamma_in
    q_gamma[1:-1] += b[:, None] * gamma_in
    q_gamma[2:] += c[:, None] * gamma_in
    ys = y - d[:, None] * q_gamma
    gamma = np.zeros_like(y)
    gamma[1:-1] = gamma_in
    hh = h[:, None]
    yd = np.empty_like(y)
    yd[:-1] = (ys[1:] - ys[:-1]) / hh - hh * (2.0 * gamma[:-1] + gamma[1:]) / 6.0
    yd[-1] = (ys[-1] - ys[-2]) / hh[-1] + hh[-1] * (gamma[-2] + 2.0 * gamma[-1]) / 6.0
    return ys, yd, gamma


# --------------------------------------------------------------------------------------------
# Exact first-order-hold discretization of the transformation system
# --------------------------------------------------------------------------------------------
def foh_matrices(
    dt_s: np.ndarray | float, tau_s: float, alpha_y: float, beta_y: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Ramp-invariant discretization of ``ẋ = A x + B u``, ``x = (y − g, ẏ)``, for steps ``dt_s``.

    ``A = [[0, 1], [−α_y β_y/τ², −α_y/τ]]``, ``B = (0, 1)``. With ``u`` linear over the step::

        x_{k+1} = Φ x_k + Γ₁ u_k + Γ₂ (u_{k+1} − u_k)
        Φ = e^{A Δt},  Γ₁ = A⁻¹(Φ − I) B,  Γ₂ = (A⁻²(Φ − I)/Δt − A⁻¹) B

    ``e^{At} = e^{μt}(cosh(δt) I + sinh(δt)/δ (A − μI))`` with ``μ = −α_y/(2τ)``,
    ``δ² = μ² − α_y β_y/τ²`` (complex for under-damping, ``sinh(δt)/δ → t`` when critically damped).
    Vectorized over ``dt_s``: returns ``Φ (K, 2, 2)``, ``Γ₁ (K, 2)``, ``Γ₂ (K, 2)``.
    """
    dt = np.atleast_1d(np.asarray(dt_s, dtype=float))
    k_spring = alpha_y * beta_y / tau_s**2
    damping = alpha_y / tau_s
    a_mat = np.array([[0.0, 1.0], [-k_spring, -damping]])
    mu = -0.5 * damping
    delta = np.sqrt(complex(mu * mu - k_spring))
    z = delta * dt
    cosh_term = np.cosh(z).real
    if delta == 0:
        sinh_term = dt.copy()
    else:
        sinh_term = (np.sinh(z) / delta).real
    growth = np.exp(mu * dt)
    eye = np.eye(2)
    phi = growth[:, None, None] * (
        cosh_term[:, None, None] * eye + sinh_term[:, None, None] * (a_mat - mu * eye)
    )
    a_inv = np.linalg.inv(a_mat)
    a_inv_b = a_inv[:, 1]  # A⁻¹ B
    phi_minus_i_b = phi[:, :, 1] - eye[None, :, 1]  # (Φ − I) B, (K, 2)
    gamma1 = phi_minus_i_b @ a_inv.T  # A⁻¹ (Φ − I) B
    gamma2 = (gamma1 @ a_inv.T) / dt[:, None] - a_inv_b[None, :]
    return phi, gamma1, gamma2


# --------------------------------------------------------------------------------------------
# Results and state
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DmpRollout:
    """An open-loop DMP rollout on a time grid.

    ``t_s`` (K,) time since the DMP start in s; ``y``, ``yd``, ``ydd`` (K, n) joint positions (rad),
    velocities (rad/s) and accelerations (rad/s²); ``x`` (K,) the phase.
    """

    t_s: np.ndarray
    y: np.ndarray
    yd: np.ndarray
    ydd: np.ndarray
    x: np.ndarray


@dataclass(frozen=True)
class DmpState:
    """State of one DMP execution for :meth:`Dmp.step`.

    ``t_s`` time since start (s), ``y``/``yd`` joint positions (rad) and velocities (rad/s), ``x``
    the phase at ``t_s``, and the generation parameters ``y0``, ``goal`` (rad) and ``tau_s`` (s).
    """

    t_s: float
    y: np.ndarray
    yd: np.ndarray
    x: float
    y0: np.ndarray
    goal: np.ndarray
    tau_s: float


# --------------------------------------------------------------------------------------------
# The DMP
# --------------------------------------------------------------------------------------------
class Dmp:
    """A learned joint-space DMP (see the module docstring for the equations).

    Build with :meth:`fit` (from a demonstration) or :meth:`load`; the constructor takes the learned
    parameters directly. Attributes: ``weights`` (N, n), ``centers``/``widths`` (N,), ``y0`` and
    ``goal`` (n,) in rad (the demonstration's), ``duration_s`` (demonstration duration, the default
    ``τ``), ``alpha_y``, ``beta_y``, ``alpha_x``, ``formulation``, ``joint_names``, ``n_joints``,
    ``n_basis`` and ``fit_info`` (how it was learned: regression, smoothing window, samples).
    """

    def __init__(
        self,
        *,
        weights: np.ndarray,
        y0: np.ndarray,
        goal: np.ndarray,
        duration_s: float,
        alpha_y: float = DEFAULT_ALPHA_Y,
        beta_y: float | None = None,
        alpha_x: float | None = None,
        formulation: str = FORMULATIONS[0],
        joint_names: tuple[str, ...] | list[str] | None = None,
        fit_info: dict[str, Any] | None = None,
    ) -> None:
        w = np.array(weights, dtype=float)
        if w.ndim != 2:
            raise DmpError(f"weights must be an (n_basis, n_joints) array, got shape {w.shape}")
        n_basis, n_joints = w.shape
        if n_joints < 1:
            raise DmpError("weights must have at least one joint column")
        if joint_names is None:
            joint_names = tuple(f"j{i + 1}" for i in range(n_joints))
        names = tuple(str(name) for name in joint_names)
        if len(names) != n_joints:
            raise DmpError(f"{len(names)} joint names given for {n_joints} joints: {names}")
        if len(set(names)) != len(names):
            raise DmpError(f"joint names must be unique, got {names}")
        if formulation not in FORMULATIONS:
            raise DmpError(f"formulation must be one of {FORMULATIONS}, got {formulation!r}")
        self.alpha_y = _positive_float(alpha_y, "alpha_y")
        self.beta_y = self.alpha_y / 4.0 if beta_y is None else _positive_float(beta_y, "beta_y")
        self.alpha_x = (
            -math.log(DEFAULT_PHASE_END) if alpha_x is None else _positive_float(alpha_x, "alpha_x")
        )
        self.centers, self.widths = basis_centers_widths(n_basis, self.alpha_x)
        self.centers.setflags(write=False)
        self.widths.setflags(write=False)
        bad = np.argwhere(~np.isfinite(w))
        if bad.size:
            i, j = (int(v) for v in bad[0])
            raise DmpError(
                f"weight {i} of joint '{names[j]}' is {float(w[i, j])!r}; must be finite"
            )
        self.weights = _readonly(w)
        self.joint_names = names
        self.n_joints = n_joints
        self.n_basis = n_basis
        self.formulation = formulation
        self.y0 = _readonly(_joint_vector(y0, n_joints, "y0", names))
        self.goal = _readonly(_joint_vector(goal, n_joints, "goal", names))
        self.duration_s = _positive_float(duration_s, "duration_s")
        self.fit_info: dict[str, Any] = dict(fit_info or {})
        self._step_cache: tuple[tuple[float, float], np.ndarray, np.ndarray, np.ndarray] | None
        self._step_cache = None

    def __repr__(self) -> str:
        return (
            f"Dmp(n_joints={self.n_joints}, n_basis={self.n_basis}, formulation="
            f"{self.formulation!r}, duration_s={self.duration_s:g}, joints={self.joint_names})"
        )

    # ---------------------------------------------------------------------------- learning
    @classmethod
    def fit(
        cls,
        t_s: np.ndarray,
        q: np.ndarray,
        *,
        n_basis: int = 50,
        alpha_y: float = DEFAULT_ALPHA_Y,
        beta_y: float | None = None,
        alpha_x: float | None = None,
        formulation: str = FORMULATIONS[0],
        smoothing_window_s: float | None = None,
        joint_names: tuple[str, ...] | list[str] | None = None,
        regression: str = REGRESSIONS[0],
        source: str = "<array>",
    ) -> Dmp:
        """Learn a DMP from one demonstration: time stamps ``t_s`` (N,) in s, joints ``q`` (N, n)
        in rad.

        ``τ`` defaults to the demonstration's duration, ``y0``/``g`` to its smoothed first and last
        samples. ``beta_y`` defaults to ``alpha_y / 4``, ``alpha_x`` to ``−ln 0.01`` (``x(τ) =
        0.01``). ``smoothing_window_s`` (see :func:`demo_derivatives`) defaults to
        ``min(DEFAULT_SMOOTHING_WINDOW_S, DEFAULT_SMOOTHING_FRACTION · duration)``, i.e. 0.1 s for
        demos of 10 s or longer. The demo should start and end at rest (the rollout starts at
        rest); ``fit_info`` records its end speeds. Needs at least ``max(3, n_basis)`` samples.
        Raises :class:`DemoError` for a bad demonstration (naming ``source``, e.g. the demo file,
        and the sample/joint), :class:`DmpError` for bad parameters.
        """
        from cowlift_drake.dmp.demo import validate_demo  # local: demo.py imports nothing from here

        if formulation not in FORMULATIONS:
            raise DmpError(f"formulation must be one of {FORMULATIONS}, got {formulation!r}")
        if regression not in REGRESSIONS:
            raise DmpError(f"regression must be one of {REGRESSIONS}, got {regression!r}")
        centers, widths = basis_centers_widths(
            n_basis, -math.log(DEFAULT_PHASE_END) if alpha_x is None else alpha_x
        )
        t = np.asarray(t_s, dtype=float)
        y_raw = np.asarray(q, dtype=float)
        validate_demo(t, y_raw, joint_names, source,
                      min_samples=max(_MIN_SPLINE_SAMPLES, int(n_basis)))
        t = t - t[0]
        tau = float(t[-1])
        probe = cls(
            weights=np.zeros((n_basis, y_raw.shape[1])),
            y0=np.zeros(y_raw.shape[1]),
            goal=np.zeros(y_raw.shape[1]),
            duration_s=tau,
            alpha_y=alpha_y,
            beta_y=beta_y,
            alpha_x=alpha_x,
            formulation=formulation,
            joint_names=joint_names,
        )  # validates the gains and names
        ay, by, ax = probe.alpha_y, probe.beta_y, probe.alpha_x
        if smoothing_window_s is None:
            window = min(DEFAULT_SMOOTHING_WINDOW_S, DEFAULT_SMOOTHING_FRACTION * tau)
        else:
            window = float(smoothing_window_s)
        y, yd, ydd = demo_derivatives(t, y_raw, window)
        y0, goal = y[0].copy(), y[-1].copy()
        span = goal - y0
        if formulation == "paper":
            small = np.flatnonzero(np.abs(span) < _PAPER_MIN_SPAN_RAD)
            if small.size:
                j = int(small[0])
                raise DmpError(
                    f"joint '{probe.joint_names[j]}' moves {span[j]:.3g} rad between start and "
                    "goal; the paper formulation scales the forcing term by (g − y0) and cannot "
                    "learn it; use formulation='robust'"
                )
        x = phase(t, tau, ax)
        f_d = tau * tau * ydd - ay * (by * (goal - y) - tau * yd)
        if formulation == "paper":
            target = f_d  # regressor x (g − y0): fit with x, divide by (g − y0) below
        else:
            target = f_d / (ay * by) + span[None, :] * x[:, None]
        quad = _trapezoid_weights(t)
        if regression == "least_squares":
            weights = _end_constrained_lstsq(
                _normalized_basis(x, centers, widths), x, target, np.sqrt(quad)
            )
        else:
            psi = _raw_basis(x, centers, widths)
            num = psi.T @ (target * (quad * x)[:, None])
            den = psi.T @ (quad * x * x)
            empty = np.flatnonzero(den <= 0.0)
            if empty.size:
                raise DmpError(
                    f"basis function {int(empty[0])} has no weight on any demo sample; use "
                    f"fewer than {n_basis} basis functions or a denser demo"
                )
            weights = num / den[:, None]
        if formulation == "paper":
            weights = weights / span[None, :]
        info = {
            "regression": regression,
            "smoothing_window_s": window,
            "n_samples": int(t.size),
            "start_speed_rad_s": float(np.abs(yd[0]).max()),
            "end_speed_rad_s": float(np.abs(yd[-1]).max()),
        }
        return cls(
            weights=weights,
            y0=y0,
            goal=goal,
            duration_s=tau,
            alpha_y=ay,
            beta_y=by,
            alpha_x=ax,
            formulation=formulation,
            joint_names=probe.joint_names,
            fit_info=info,
        )

    @classmethod
    def from_demo(cls, demo: Any, **kwargs: Any) -> Dmp:
        """:meth:`fit` on a :class:`cowlift_drake.dmp.demo.Demo` (uses its joint names)."""
        kwargs.setdefault("joint_names", demo.joint_names)
        return cls.fit(demo.t_s, demo.q, **kwargs)

    # ---------------------------------------------------------------------------- evaluation
    def _generation(self, y0: Any, goal: Any, tau: Any) -> tuple[np.ndarray, np.ndarray, float]:
        y0v = self.y0 if y0 is None else _joint_vector(y0, self.n_joints, "y0", self.joint_names)
        gv = (
            self.goal
            if goal is None
            else _joint_vector(goal, self.n_joints, "goal", self.joint_names)
        )
        tau_s = self.duration_s if tau is None else _positive_float(tau, "tau")
        return np.asarray(y0v, dtype=float), np.asarray(gv, dtype=float), tau_s

    def phase(self, t_s: np.ndarray | float, tau: float | None = None) -> np.ndarray:
        """Phase ``x(t) = exp(−α_x t/τ)`` at times ``t_s`` (s) since start."""
        tau_s = self.duration_s if tau is None else _positive_float(tau, "tau")
        return phase(t_s, tau_s, self.alpha_x)

    def forcing(self, x: np.ndarray | float, y0: Any = None, goal: Any = None) -> np.ndarray:
        """Forcing term ``F(x)`` (rad, in ``τ²``-scaled units) at phases ``x``; returns (K, n)."""
        y0v, gv, _ = self._generation(y0, goal, None)
        return self._forcing(np.atleast_1d(np.asarray(x, dtype=float)), y0v, gv)

    def _forcing(self, x: np.ndarray, y0: np.ndarray, goal: np.ndarray) -> np.ndarray:
        fx = _basis_mix(np.maximum(x, self.centers[-1]), self.centers, self.widths, self.weights)
        fx *= x[:, None]
        span = goal - y0
        if self.formulation == "paper":
            return fx * span[None, :]
        ab = self.alpha_y * self.beta_y
        return ab * (fx - span[None, :] * x[:, None])

    def _accel(
        self, y: np.ndarray, yd: np.ndarray, forcing: np.ndarray, goal: np.ndarray, tau: float
    ) -> np.ndarray:
        """``ÿ = (α_y (β_y (g − y) − τ ẏ) + F) / τ²``."""
        return (self.alpha_y * (self.beta_y * (goal - y) - tau * yd) + forcing) / (tau * tau)

    def rollout(
        self,
        t_s: np.ndarray | None = None,
        *,
        y0: Any = None,
        goal: Any = None,
        tau: float | None = None,
        dt_s: float = 0.001,
        t_end_s: float | None = None,
    ) -> DmpRollout:
        """Open-loop rollout from rest at ``y0`` toward ``goal`` (defaults: the demonstration's).

        ``tau`` (s) is the temporal scaling (default: the demonstration duration); the same motion
        is stretched in time by ``tau / duration_s``. ``t_s``: the time grid (s, strictly
        increasing, any spacing and origin); the DMP starts at ``t_s[0]``, so a demonstration's
        own time stamps give the rollout on its grid. Without ``t_s`` the grid is uniform from 0
        to ``t_end_s`` (default ``tau``) with the largest step ≤ ``dt_s`` that fits exactly; with
        the robust formulation and a moved goal, use :meth:`settle_time_s` as ``t_end_s`` to
        end on the goal. Exact for the linear system with ``F`` linear between grid points
        (module docstring); the error is ``≈ Δt²/12 · |ÿ|``, so keep a given grid fine.
        """
        y0v, gv, tau_s = self._generation(y0, goal, tau)
        if t_s is None:
            dt_max = _positive_float(dt_s, "dt_s")
            t_end = tau_s if t_end_s is None else _positive_float(t_end_s, "t_end_s")
            n_steps = max(1, math.ceil(t_end / dt_max - 1e-9))
            t = np.linspace(0.0, t_end, n_steps + 1)
        else:
            t = np.array(t_s, dtype=float).reshape(-1)
            if t.size == 0:
                raise DmpError("t_s is empty")
            bad = np.flatnonzero(~np.isfinite(t))
            if bad.size:
                raise DmpError(
                    f"t_s[{int(bad[0])}] is {float(t[bad[0]])!r}; time stamps must be finite"
                )
            bad = np.flatnonzero(np.diff(t) <= 0.0)
            if bad.size:
                i = int(bad[0]) + 1
                raise DmpError(
                    f"t_s must strictly increase: t_s[{i}] = {float(t[i])!r} s follows "
                    f"t_s[{i - 1}] = {float(t[i - 1])!r} s"
                )
        t_rel = t - t[0]
        x = phase(t_rel, tau_s, self.alpha_x)
        forcing = self._forcing(x, y0v, gv)
        u = forcing / (tau_s * tau_s)
        err, vel = self._integrate(t_rel, u, y0v - gv, tau_s)
        y = err + gv[None, :]
        y[0] = y0v  # exactly, not (y0 − g) + g
        ydd = self._accel(y, vel, forcing, gv[None, :], tau_s)
        return DmpRollout(t_s=t, y=y, yd=vel, ydd=ydd, x=x)

    def settle_time_s(
        self, y0: Any = None, goal: Any = None, tau: float | None = None, tol_rad: float = 1e-4
    ) -> float:
        """Time (s) after which a rollout to a moved ``goal`` stays within ``tol_rad`` of where the
        demonstration's own rollout would be (so, with an accurate fit, of the goal).

        Paper formulation: ``tau`` (the rollout is an exact rescaling of the demonstration's).
        Robust formulation: the rollout is ``y_demo(t) + Δg − (Δg − Δy0) z(t)``; this returns
        the larger of ``tau`` and the last time ``max_j |Δg_j − Δy0_j| · |z(t)| > tol_rad``
        (``z`` the unit response, computed on a 1000-step-per-τ grid; about ``2 τ`` for a
        0.3 rad change and the default gains).
        """
        y0v, gv, tau_s = self._generation(y0, goal, tau)
        tol = _positive_float(tol_rad, "tol_rad")
        if self.formulation == "paper":
            return tau_s
        shift = float(np.max(np.abs((gv - self.goal) - (y0v - self.y0))))
        if shift <= tol:
            return tau_s
        unit = Dmp(
            weights=np.zeros((self.n_basis, 1)),
            y0=[1.0],
            goal=[0.0],
            duration_s=tau_s,
            alpha_y=self.alpha_y,
            beta_y=self.beta_y,
            alpha_x=self.alpha_x,
            formulation="robust",
        )
        horizon = tau_s
        while True:
            horizon *= 2.0
            z = unit.rollout(dt_s=tau_s / 1000.0, t_end_s=horizon)
            above = np.flatnonzero(np.abs(z.y[:, 0]) * shift > tol)
            if above.size and above[-1] < z.t_s.size - 1:
                return max(tau_s, float(z.t_s[above[-1] + 1]))
            if not above.size:
                return tau_s
            if horizon > 1e3 * tau_s:
                raise DmpError(f"the rollout does not settle within {tol} rad by t = {horizon} s")

    def _integrate(
        self, t: np.ndarray, u: np.ndarray, e0: np.ndarray, tau: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Propagate ``X = (y − g, ẏ)`` from ``(e0, 0)`` over grid ``t`` with input ``u`` (K, n)."""
        n_t, n_j = u.shape
        err = np.empty((n_t, n_j))
        vel = np.empty((n_t, n_j))
        err[0] = e0
        vel[0] = 0.0
        if n_t == 1:
            return err, vel
        steps = np.diff(t)
        mean_step = float(steps.mean())
        uniform = bool(np.all(np.abs(steps - mean_step) <= 1e-9 * mean_step))
        if not uniform:
            phi, g1, g2 = foh_matrices(steps, tau, self.alpha_y, self.beta_y)
            state = np.stack([e0, np.zeros(n_j)])  # (2, n)
            ga = g1 - g2
            for k in range(n_t - 1):
                state = phi[k] @ state + ga[k][:, None] * u[k] + g2[k][:, None] * u[k + 1]
                err[k + 1] = state[0]
                vel[k + 1] = state[1]
            return err, vel
        phi3, g13, g23 = foh_matrices(mean_step, tau, self.alpha_y, self.beta_y)
        phi, g1, g2 = phi3[0], g13[0], g23[0]
        ga = g1 - g2
        x0 = np.stack([e0, np.zeros(n_j)])
        x1 = phi @ x0 + ga[:, None] * u[0] + g2[:, None] * u[1]
        err[1], vel[1] = x1[0], x1[1]
        if n_t == 2:
            return err, vel
        # Cayley–Hamilton (Φ² + p1 Φ + p2 I = 0) turns X_{k+1} = Φ X_k + Γa u_k + Γ₂ u_{k+1}
        # into X_{k+2} = −p1 X_{k+1} − p2 X_k + Γ₂ u_{k+2} + (Γa + M Γ₂) u_{k+1} + M Γa u_k,
        # M = Φ + p1 I: one 2nd-order IIR filter per state component, all joints at once.
        p1 = -float(np.trace(phi))
        p2 = float(np.linalg.det(phi))
        m = phi + p1 * np.eye(2)
        taps = np.stack([g2, ga + m @ g2, m @ ga], axis=1)  # (2 components, 3 taps)
        den = np.array([1.0, p1, p2])
        for comp, out in ((0, err), (1, vel)):
            _, b1, b2 = taps[comp]
            # direct form II transposed state from the past outputs X_1, X_0 and inputs u_1, u_0
            zi = np.stack(
                [
                    b1 * u[1] + b2 * u[0] - p1 * x1[comp] - p2 * x0[comp],
                    b2 * u[1] - p2 * x1[comp],
                ]
            )
            out[2:] = lfilter(taps[comp], den, u[2:], axis=0, zi=zi)[0]
        return err, vel

    # ---------------------------------------------------------------------------- stepping
    def initial_state(self, y0: Any = None, goal: Any = None, tau: float | None = None) -> DmpState:
        """State at ``t = 0``: at rest at ``y0`` (defaults as in :meth:`rollout`)."""
        y0v, gv, tau_s = self._generation(y0, goal, tau)
        return DmpState(
            t_s=0.0,
            y=_readonly(y0v),
            yd=_readonly(np.zeros(self.n_joints)),
            x=1.0,
            y0=_readonly(y0v),
            goal=_readonly(gv),
            tau_s=tau_s,
        )

    def _check_state(self, state: DmpState) -> None:
        if not isinstance(state, DmpState):
            raise DmpError(f"state must be a DmpState, got {type(state).__name__}")
        for name in ("y", "yd", "y0", "goal"):
            _joint_vector(getattr(state, name), self.n_joints, f"state.{name}", self.joint_names)

    def step(self, state: DmpState, dt_s: float) -> DmpState:
        """Advance ``state`` by ``dt_s`` (s) with the same exact update as :meth:`rollout`
        (``F`` linear over the step, the phase analytic), so stepping over a grid reproduces the
        batch rollout on that grid."""
        self._check_state(state)
        dt = _positive_float(dt_s, "dt_s")
        tau = state.tau_s
        t0, t1 = float(state.t_s), float(state.t_s) + dt
        x01 = phase(np.array([t0, t1]), tau, self.alpha_x)
        u = self._forcing(x01, state.y0, state.goal) / (tau * tau)
        key = (dt, tau)
        if self._step_cache is None or self._step_cache[0] != key:
            phi, g1, g2 = foh_matrices(dt, tau, self.alpha_y, self.beta_y)
            self._step_cache = (key, phi[0], g1[0] - g2[0], g2[0])
        _, phi1, ga1, g21 = self._step_cache
        x_now = np.stack([state.y - state.goal, state.yd])
        x_next = phi1 @ x_now + ga1[:, None] * u[0] + g21[:, None] * u[1]
        return DmpState(
            t_s=t1,
            y=_readonly(x_next[0] + state.goal),
            yd=_readonly(x_next[1]),
            x=float(x01[1]),
            y0=state.y0,
            goal=state.goal,
            tau_s=tau,
        )

    def acceleration(
        self, t_s: float, y: Any, yd: Any, *, y0: Any = None, goal: Any = None, tau: Any = None
    ) -> np.ndarray:
        """``ÿ`` (rad/s²) of the transformation system at time ``t_s`` (s) and state ``y``, ``ẏ``:
        the right-hand side for a continuous-state integration (phase taken analytic)."""
        y0v, gv, tau_s = self._generation(y0, goal, tau)
        yv = _joint_vector(y, self.n_joints, "y", self.joint_names)
        ydv = _joint_vector(yd, self.n_joints, "yd", self.joint_names)
        x = phase(np.array([float(t_s)]), tau_s, self.alpha_x)
        forcing = self._forcing(x, y0v, gv)[0]
        return self._accel(yv, ydv, forcing, gv, tau_s)

    # ---------------------------------------------------------------------------- files
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the DMP to a versioned ``.npz`` file (atomically: temporary file, then rename).

        Keys: ``format`` (``"cowlift_dmp"``), ``version`` (1), ``formulation``, ``weights``
        (N, n), ``centers``, ``widths`` (N,), ``y0``, ``goal`` (n,) rad, ``duration_s``,
        ``alpha_y``, ``beta_y``, ``alpha_x``, ``joint_names`` and ``fit_info`` (a JSON string).
        """
        target = Path(path)
        arrays: dict[str, np.ndarray] = {
            "format": np.array(FILE_FORMAT),
            "version": np.array(FILE_VERSION),
            "formulation": np.array(self.formulation),
            "weights": np.asarray(self.weights),
            "centers": np.asarray(self.centers),
            "widths": np.asarray(self.widths),
            "y0": np.asarray(self.y0),
            "goal": np.asarray(self.goal),
            "duration_s": np.array(self.duration_s),
            "alpha_y": np.array(self.alpha_y),
            "beta_y": np.array(self.beta_y),
            "alpha_x": np.array(self.alpha_x),
            "joint_names": np.array(self.joint_names, dtype=str),
            "fit_info": np.array(json.dumps(self.fit_info, sort_keys=True)),
        }
        if target.is_dir():
            raise DmpError(f"{target}: is a directory, expected the path of a .npz file to write")
        opened = False
        try:
            with atomic_open(target, "wb", suffix="", mkdir=False, permissions=None,
                             fsync=True) as handle:
                opened = True
                np.savez(handle, **arrays)
        except OSError as exc:
            if opened:
                raise
            raise DmpError(
                f"{target}: cannot write the DMP ({exc.strerror or exc}: {target.parent})"
            ) from None

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Dmp:
        """Read a DMP written by :meth:`save`; :class:`DmpError` names the file and the bad key."""
        source = Path(path)
        try:
            with np.load(source, allow_pickle=False) as data:
                contents = {key: data[key] for key in data.files}
        except FileNotFoundError:
            raise DmpError(f"{source}: no such DMP file") from None
        except (OSError, ValueError) as exc:
            raise DmpError(f"{source}: not a DMP .npz file ({exc})") from None

        def get(key: str) -> np.ndarray:
            if key not in contents:
                raise DmpError(f"{source}: missing key '{key}' (not a {FILE_FORMAT} file?)")
            return contents[key]

        if str(get("format")) != FILE_FORMAT:
            raise DmpError(f"{source}: format is {str(get('format'))!r}, expected {FILE_FORMAT!r}")
        version = int(get("version"))
        if version != FILE_VERSION:
            raise DmpError(
                f"{source}: DMP file version {version} is not supported (this code reads "
                f"version {FILE_VERSION})"
            )
        try:
            dmp = cls(
                weights=get("weights"),
                y0=get("y0"),
                goal=get("goal"),
                duration_s=float(get("duration_s")),
                alpha_y=float(get("alpha_y")),
                beta_y=float(get("beta_y")),
                alpha_x=float(get("alpha_x")),
                formulation=str(get("formulation")),
                joint_names=tuple(str(s) for s in get("joint_names").reshape(-1)),
                fit_info=_parse_fit_info(str(get("fit_info")), source),
            )
        except DmpError as exc:
            raise DmpError(f"{source}: {exc}") from None
        for key in ("centers", "widths"):
            stored = np.asarray(get(key), dtype=float)
            expected = getattr(dmp, key)
            if stored.shape != expected.shape or not np.allclose(stored, expected, rtol=1e-12):
                raise DmpError(
                    f"{source}: stored '{key}' do not match the basis rule for n_basis="
                    f"{dmp.n_basis}, alpha_x={dmp.alpha_x:g}"
                )
        return dmp
