"""WrenchCompensation: the human's force in world from the wrist F/T reading.

The wrist sensor feels everything beyond it: the gripper's and the part's weight, an offset (bias)
of its own, and the human's push or pull on the part. This system removes the tared bias and the
payload's gravity, expressed through the sensor's current orientation, and rotates what is left
into the world frame. :func:`tare` and :func:`identify_payload` compute the parameters from static
readings.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from cowlift_drake.errors import CowliftError
from cowlift_drake.systems._path_util import cross3_list

#: Standard gravity in world (m/s²), z up.
GRAVITY_W = (0.0, 0.0, -9.81)

#: Reading conventions: which wrench the ``wrench_sensor`` input carries (both ``[τ; f]`` about the
#: sensor frame origin So, expressed in the sensor frame S).
#: - ``"tool_on_sensor"``: the wrench the tool side exerts on the sensor (what a real F/T sensor
#:   and ``station_systems.WrenchFromReaction`` report): a hanging tool reads ``f = m g`` (down).
#: - ``"sensor_on_tool"``: the opposite, e.g. MultibodyPlant's raw weld reaction ``F_CJc`` on the
#:   tool (child) body when the weld's child frame is S.
CONVENTIONS = ("tool_on_sensor", "sensor_on_tool")


class CalibrationError(CowliftError):
    """Static readings are insufficient or inconsistent for taring / payload identification."""


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _vec(value: Sequence[float] | np.ndarray, n: int, name: str) -> np.ndarray:
    a = np.asarray(value, dtype=float).reshape(-1)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise CowliftError(f"WrenchCompensation: {name} must be {n} finite numbers, got {value!r}")
    return a


def _sign(convention: str) -> float:
    if convention not in CONVENTIONS:
        raise CowliftError(
            f"WrenchCompensation: convention must be one of {CONVENTIONS}, got {convention!r}"
        )
    return 1.0 if convention == "tool_on_sensor" else -1.0


def payload_wrench(
    R_WS: np.ndarray, mass_kg: float, p_SCm_S: np.ndarray, gravity_W: np.ndarray
) -> np.ndarray:
    """Gravity wrench of the payload on the sensor, ``[τ; f]`` about So in S (N·m, N).

    ``f_g = m R_WSᵀ g_W``, ``τ_g = p_SCm × f_g``.
    """
    return np.array(_payload_wrench(np.asarray(R_WS, dtype=float).tolist(), float(mass_kg),
                                    list(p_SCm_S), list(gravity_W)))


def _payload_wrench(R: list, mass_kg: float, p_SCm_S, gravity_W) -> list[float]:
    """:func:`payload_wrench` on plain floats (``R`` = R_WS as nested lists)."""
    gx, gy, gz = (float(x) for x in gravity_W)
    f = [mass_kg * (R[0][i] * gx + R[1][i] * gy + R[2][i] * gz) for i in range(3)]
    return cross3_list(p_SCm_S, f) + f


def tare(
    reading: Sequence[float],
    X_WS: RigidTransform,
    payload_mass_kg: float = 0.0,
    p_SCm_S: Sequence[float] = (0.0, 0.0, 0.0),
    gravity_W: Sequence[float] = GRAVITY_W,
    convention: str = "tool_on_sensor",
) -> np.ndarray:
    """Bias (6, ``[τ; f]`` in S, in the ``tool_on_sensor`` sense) from one static reading.

    The reading must be taken at rest with nobody touching the part:
    ``bias = sign · reading − payload_wrench(R_WS)``.
    """
    load = _sign(convention) * _vec(reading, 6, "reading")
    R_WS = X_WS.rotation().matrix()
    return load - payload_wrench(
        R_WS, float(payload_mass_kg), _vec(p_SCm_S, 3, "p_SCm_S"), _vec(gravity_W, 3, "gravity_W")
    )


@dataclass
class PayloadEstimate:
    """Result of :func:`identify_payload`: mass (kg), CoM in S (m), bias (6, in S), RMS residual."""

    mass_kg: float
    p_SCm_S: np.ndarray
    bias: np.ndarray
    residual_rms: float


def identify_payload(
    readings: Sequence[Sequence[float]],
    poses: Sequence[RigidTransform],
    gravity_W: Sequence[float] = GRAVITY_W,
    convention: str = "tool_on_sensor",
) -> PayloadEstimate:
    """Least-squares payload mass, centre of mass and bias from static readings.

    With ``g_S = R_WSᵀ g_W`` at each pose, the static load ``[τ; f]`` is linear in the unknowns:
    ``f = m g_S + b_f`` and ``τ = −[g_S]ₓ (m p_SCm) + b_τ``. Needs at least three orientations
    whose gravity directions (in S) are not all coplanar with a common axis (in practice: three
    clearly different wrist orientations); otherwise :class:`CalibrationError`.
    """
    sign = _sign(convention)
    g_W = _vec(gravity_W, 3, "gravity_W")
    if len(readings) != len(poses) or len(readings) < 3:
        raise CalibrationError(
            f"identify_payload: need ≥ 3 (reading, pose) pairs, got {len(readings)} readings and "
            f"{len(poses)} poses"
        )
    A_f, b_f, A_t, b_t = [], [], [], []
    for i, (reading, X_WS) in enumerate(zip(readings, poses, strict=True)):
        load = sign * _vec(reading, 6, f"readings[{i}]")
        g_S = X_WS.rotation().matrix().T @ g_W
        A_f.append(np.hstack([g_S[:, None], np.eye(3)]))
        b_f.append(load[3:])
        A_t.append(np.hstack([-_skew(g_S), np.eye(3)]))
        b_t.append(load[:3])
    A_f, b_f, A_t, b_t = np.vstack(A_f), np.concatenate(b_f), np.vstack(A_t), np.concatenate(b_t)
    for name, A in (("force", A_f), ("torque", A_t)):
        if np.linalg.matrix_rank(A, tol=1e-6 * np.linalg.norm(g_W)) < A.shape[1]:
            raise CalibrationError(
                f"identify_payload: the poses do not excite all {name} unknowns; use at least "
                "three clearly different sensor orientations"
            )
    x_f, *_ = np.linalg.lstsq(A_f, b_f, rcond=None)
    x_t, *_ = np.linalg.lstsq(A_t, b_t, rcond=None)
    mass = float(x_f[0])
    if mass <= 0.0:
        raise CalibrationError(f"identify_payload: estimated mass {mass:.4g} kg is not positive")
    residual = np.concatenate([A_f @ x_f - b_f, A_t @ x_t - b_t])
    return PayloadEstimate(
        mass_kg=mass,
        p_SCm_S=x_t[:3] / mass,
        bias=np.concatenate([x_t[3:], x_f[1:]]),
        residual_rms=float(np.sqrt(np.mean(residual**2))),
    )


class WrenchCompensation(LeafSystem):
    """The human's wrench in world from the wrist reading, bias and payload gravity removed.

    Quasi-static model of what the sensor carries (``[τ; f]`` about So, in S)::

        L = sign · wrench_sensor = bias + W_g(R_WS) + W_h
        W_g = [p_SCm × f_g; f_g],  f_g = m R_WSᵀ g_W         (payload gravity)

    where ``sign`` is +1 for ``convention="tool_on_sensor"`` (default) and −1 for
    ``"sensor_on_tool"`` (see :data:`CONVENTIONS`). The output is the rest, rotated to world::

        f_W = R_WS (L_f − bias_f − f_g) − support_force_W_N
        τ_W = R_WS (L_τ − bias_τ − τ_g)                       (about So, expressed in W)

    With the default convention, a person pushing the part along +x_W gives ``f_W ≈ +x_W · |f|``
    whatever the sensor's orientation. ``support_force_W_N`` (default 0) is the share of the part's
    weight the person is expected to carry (e.g. ``(0, 0, +29.4)`` N for half a 6 kg part): it is a
    force the person applies but not an intention to move, so it can be removed here. Not modelled:
    inertial forces of the payload when accelerating (``m a`` ≈ 3.5 N for 7 kg at 0.5 m/s²).

    Parameters: ``payload_mass_kg`` (kg, everything beyond the sensor's measuring point that the
    sensor carries: gripper + part), ``p_SCm_S`` (m, its centre of mass in S), ``bias`` (6, from
    :func:`tare` or :func:`identify_payload`), ``gravity_W`` (m/s²).

    .. pydrake_system::

        name: WrenchCompensation
        input_ports:
        - wrench_sensor
        - sensor_pose
        output_ports:
        - wrench_world
        - force_world

    Ports (direct feed-through, no state):

    - input ``wrench_sensor`` (6): the F/T reading, ``[τ; f]`` in S, N·m and N.
    - input ``sensor_pose`` (abstract ``RigidTransform``): ``X_WS``.
    - output ``wrench_world`` (6): the human's ``[τ_W; f_W]``.
    - output ``force_world`` (3): ``f_W``, N.
    """

    def __init__(
        self,
        payload_mass_kg: float = 0.0,
        p_SCm_S: Sequence[float] = (0.0, 0.0, 0.0),
        bias: Sequence[float] = (0.0,) * 6,
        *,
        gravity_W: Sequence[float] = GRAVITY_W,
        convention: str = "tool_on_sensor",
        support_force_W_N: Sequence[float] = (0.0, 0.0, 0.0),
    ):
        super().__init__()
        if not (math.isfinite(payload_mass_kg) and payload_mass_kg >= 0):
            raise CowliftError(
                f"WrenchCompensation: payload_mass_kg must be ≥ 0, got {payload_mass_kg!r}"
            )
        self._sign = _sign(convention)
        self._mass = float(payload_mass_kg)
        self._p_SCm_S = _vec(p_SCm_S, 3, "p_SCm_S")
        self._bias = _vec(bias, 6, "bias")
        self._g_W = _vec(gravity_W, 3, "gravity_W")
        self._support_W = _vec(support_force_W_N, 3, "support_force_W_N")
        self._g_list = self._g_W.tolist()
        self._p_list = self._p_SCm_S.tolist()
        self._bias_list = self._bias.tolist()
        self._support_list = self._support_W.tolist()
        self._wrench = self.DeclareVectorInputPort("wrench_sensor", 6)
        self._pose = self.DeclareAbstractInputPort("sensor_pose", Value(RigidTransform()))
        # Each output is computed from the inputs alone (no time dependence), once per change.
        inputs = {self._wrench.ticket(), self._pose.ticket()}
        self.DeclareVectorOutputPort("wrench_world", 6, self._calc_wrench, inputs)
        self.DeclareVectorOutputPort("force_world", 3, self._calc_force, inputs)

    @property
    def payload(self) -> tuple[float, np.ndarray]:
        """The payload removed: mass (kg) and centre of mass in S (m)."""
        return self._mass, self._p_SCm_S.copy()

    def compensate(self, reading: np.ndarray, R_WS: np.ndarray) -> np.ndarray:
        """The human's ``[τ_W; f_W]`` (6) from a reading (6, in S) and the rotation ``R_WS``."""
        # Plain floats: on 3-vectors numpy's per-call overhead is most of the cost.
        R = R_WS.tolist()
        g = _payload_wrench(R, self._mass, self._p_list, self._g_list)
        sign, b = self._sign, self._bias_list
        r = reading.tolist() if isinstance(reading, np.ndarray) else [float(x) for x in reading]
        h = [sign * r[i] - b[i] - g[i] for i in range(6)]
        sx, sy, sz = self._support_list
        out = [R[j][0] * h[0] + R[j][1] * h[1] + R[j][2] * h[2] for j in range(3)]
        out += [R[0][0] * h[3] + R[0][1] * h[4] + R[0][2] * h[5] - sx,
                R[1][0] * h[3] + R[1][1] * h[4] + R[1][2] * h[5] - sy,
                R[2][0] * h[3] + R[2][1] * h[4] + R[2][2] * h[5] - sz]
        return np.array(out)

    def _eval(self, context: Context) -> np.ndarray:
        X_WS: RigidTransform = self._pose.Eval(context)
        return self.compensate(self._wrench.Eval(context), X_WS.rotation().matrix())

    def _calc_wrench(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._eval(context))

    def _calc_force(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._eval(context)[3:])
