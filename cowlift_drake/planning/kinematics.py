"""Batched forward kinematics of frame origins on a serial chain (numpy, many samples at once).

Timing and verification need the TCP's position, velocity and acceleration at thousands of
samples; one Drake call per sample costs ~10 µs of Python overhead each. :class:`BatchedFrameKinematics`
walks the plant's joints from the world to each frame once, and then evaluates all N samples
together with the recursion of rigid-body kinematics (world frame W, parent frame P, joint
frames F and M, unit axis k̂, joint angle θ, r the offset of the next origin, all in W):

    fixed offset X = (R_X, p_X):   r = R p_X,  p⁺ = p + r,  R⁺ = R R_X,
                                   v⁺ = v + ω × r,  a⁺ = a + α × r + ω × (ω × r)
    revolute joint (origin on the axis):  k̂_W = R k̂,  R⁺ = R (I + sin θ K + (1 − cos θ) K²),
                                   ω⁺ = ω + k̂_W θ̇,  α⁺ = α + k̂_W θ̈ + ω × k̂_W θ̇

(K the cross-product matrix of k̂). For a frame T the result is p_WT(q), v = J_v(q) q̇ and
a = J_v(q) q̈ + J̇_v(q, q̇) q̇ — the same quantities as ``CalcJacobianTranslationalVelocity`` and
``CalcBiasTranslationalAcceleration``; with q̇ = q'(s) and q̈ = q''(s) they are the path
derivatives p'(s) and p''(s). Only revolute and weld joints from the world are supported
(:meth:`BatchedFrameKinematics.build` returns ``None`` otherwise, and callers fall back to Drake); every
built instance is compared with Drake at a few random states before use.

Units: m, m/s, m/s², rad.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame, JacobianWrtVariable
from pydrake.systems.framework import Context

from cowlift_drake.errors import PlanningError

#: Largest disagreement with Drake accepted by the self-check (relative to the value's scale).
SELF_CHECK_TOLERANCE = 1e-9


class BatchedFrameKinematics:
    """Position, velocity and acceleration of frame origins for many joint states at once.

    Build with :meth:`build`; call :meth:`evaluate` with q (N × n) and optionally q̇, q̈.
    (Plain numpy for planning; the station's LeafSystem with pose and velocity output ports is
    :class:`cowlift_drake.station.systems.FrameKinematics`.)
    """

    def __init__(self, programs: list[list[tuple]], num_positions: int):
        self._programs = programs
        self._n = num_positions

    @property
    def num_frames(self) -> int:
        return len(self._programs)

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def build(
        cls,
        plant: MultibodyPlant,
        context: Context,
        frames: Sequence[Frame],
        *,
        self_check: bool = True,
    ) -> BatchedFrameKinematics | None:
        """Kinematics of ``frames`` of ``plant``, or None if a joint on the way is not revolute
        or weld. Fixed poses are read from ``context`` (which the self-check then modifies)."""
        by_child = {}
        for index in plant.GetJointIndices():
            joint = plant.get_joint(index)
            by_child[joint.child_body().index()] = joint
        world = plant.world_body().index()
        programs = []
        for frame in frames:
            ops: list[tuple] = [("fixed", frame.CalcPoseInBodyFrame(context))]
            body = frame.body().index()
            while body != world:
                joint = by_child.get(body)
                if joint is None:  # a free body: not a serial chain from the world
                    return None
                X_BM = joint.frame_on_child().CalcPoseInBodyFrame(context)
                ops.append(("fixed", X_BM.inverse()))
                kind = joint.type_name()
                if kind == "revolute":
                    ops.append(("revolute", np.asarray(joint.revolute_axis(), float),
                                joint.position_start(), joint.velocity_start()))
                elif kind == "weld":
                    ops.append(("fixed", joint.X_FM()))
                else:
                    return None
                ops.append(("fixed", joint.frame_on_parent().CalcPoseInBodyFrame(context)))
                body = joint.parent_body().index()
            programs.append(cls._compile(ops[::-1]))
        if plant.num_positions() != plant.num_velocities():
            return None
        kin = cls(programs, plant.num_positions())
        if self_check:
            kin.check_against_drake(plant, context, frames)
        return kin

    @staticmethod
    def _compile(ops: list[tuple]) -> list[tuple]:
        """Merge consecutive fixed transforms into one (R, p) offset and turn every joint axis
        k̂ into z: Rot(k̂, θ) = A Rot_z(θ) Aᵀ with A e_z = k̂, A folded into the neighbours."""
        out: list[tuple] = []
        R_acc, p_acc = np.eye(3), np.zeros(3)
        for op in ops:
            if op[0] == "fixed":
                X = op[1]
                p_acc = p_acc + R_acc @ np.asarray(X.translation(), float)
                R_acc = R_acc @ np.asarray(X.rotation().matrix(), float)
            else:
                A = _frame_with_z(op[1])
                out.append(("fixed", R_acc @ A, p_acc))
                out.append(("revolute_z", op[2], op[3]))
                R_acc, p_acc = A.T, np.zeros(3)
        out.append(("fixed", R_acc, p_acc))
        return out

    def check_against_drake(self, plant: MultibodyPlant, context: Context,
                            frames: Sequence[Frame], n_states: int = 3, seed: int = 0) -> None:
        """Raise PlanningError unless position, J_v q̇ and J_v q̈ + J̇_v q̇ agree with Drake."""
        rng = np.random.default_rng(seed)
        lo = np.maximum(plant.GetPositionLowerLimits(), -np.pi)
        hi = np.minimum(plant.GetPositionUpperLimits(), np.pi)
        q = rng.uniform(lo, hi, size=(n_states, self._n))
        v = rng.uniform(-1.0, 1.0, size=(n_states, self._n))
        a = rng.uniform(-1.0, 1.0, size=(n_states, self._n))
        ours = self.evaluate(q, v, a)
        world = plant.world_frame()
        kv = JacobianWrtVariable.kV
        for k in range(n_states):
            plant.SetPositionsAndVelocities(context, np.concatenate([q[k], v[k]]))
            for (p_f, v_f, a_f), frame in zip(ours, frames, strict=True):
                p = frame.CalcPoseInWorld(context).translation()
                J = plant.CalcJacobianTranslationalVelocity(context, kv, frame, np.zeros(3),
                                                            world, world)
                bias = plant.CalcBiasTranslationalAcceleration(context, kv, frame, np.zeros(3),
                                                               world, world)[:, 0]
                for label, mine, drake in (("position", p_f[k], p), ("velocity", v_f[k], J @ v[k]),
                                           ("acceleration", a_f[k], J @ a[k] + bias)):
                    scale = max(1.0, float(np.linalg.norm(drake)))
                    if np.linalg.norm(mine - drake) > SELF_CHECK_TOLERANCE * scale:
                        raise PlanningError(
                            f"BatchedFrameKinematics: the batched {label} of frame {frame.name()!r} "
                            f"differs from Drake's by {np.linalg.norm(mine - drake):.3g} "
                            "(unsupported model feature)"
                        )

    # -- evaluation ---------------------------------------------------------------------------
    def evaluate(
        self, q: np.ndarray, v: np.ndarray | None = None, a: np.ndarray | None = None
    ) -> list[tuple[np.ndarray, np.ndarray | None, np.ndarray | None]]:
        """For each frame: (p (N × 3) m, v (N × 3) m/s or None, a (N × 3) m/s² or None).

        ``v`` (q̇) gives velocities; ``a`` (q̈, needs ``v``) gives accelerations.
        """
        q = np.atleast_2d(np.asarray(q, float))
        if q.shape[1] != self._n:
            raise PlanningError(f"BatchedFrameKinematics: q has {q.shape[1]} columns, expected {self._n}")
        if a is not None and v is None:
            raise PlanningError("BatchedFrameKinematics: accelerations need velocities")
        return [self._run(program, q, v, a) for program in self._programs]

    @staticmethod
    def _run(program, q, v, a):
        n = len(q)
        # Layout for speed: the rotation as its three columns, C[j] = R e_j (3 × N each, C is
        # 3 × 3 × N), vectors as 3 × N; products with a constant matrix are then one BLAS call on
        # C viewed as 3 × 3N. Every joint turns about its local z (see _compile).
        C = np.zeros((3, 3, n))
        for j in range(3):
            C[j, j] = 1.0
        p = np.zeros((3, n))
        with_v, with_a = v is not None, a is not None
        w = np.zeros((3, n)) if with_v else None  # angular velocity of the current body
        vel = np.zeros((3, n)) if with_v else None
        alpha = np.zeros((3, n)) if with_a else None
        acc = np.zeros((3, n)) if with_a else None
        qT = q.T
        vT = v.T if with_v else None
        aT = a.T if with_a else None
        for op in program:
            if op[0] == "fixed":
                R_x, p_x = op[1], op[2]
                flat = C.reshape(3, 3 * n)
                if np.any(p_x):
                    r = _vector_times(p_x, flat).reshape(3, n)
                    p = p + r
                    if with_v:
                        wr = _cross(w, r)
                        vel = vel + wr
                        if with_a:
                            acc = acc + _cross(alpha, r) + _cross(w, wr)
                C = (R_x.T @ flat).reshape(3, 3, n)
            else:
                iq, iv = op[1], op[2]
                s, c = np.sin(qT[iq]), np.cos(qT[iq])
                x_axis, y_axis, k_w = C[0], C[1], C[2]
                C = np.stack([c * x_axis + s * y_axis, c * y_axis - s * x_axis, k_w])
                if with_v:
                    kd = k_w * vT[iv]
                    if with_a:
                        alpha = alpha + k_w * aT[iv] + _cross(w, kd)
                    w = w + kd
        return p.T, (vel.T if with_v else None), (acc.T if with_a else None)


#: Columns per product in :func:`_vector_times`: OpenBLAS runs a matrix-vector product of
#: ≥ 9216 elements on several threads, whose spinning after it costs more CPU time than the
#: product (measured: the planner's CPU time up to 1.6× on a 2-core VM).
_GEMV_COLUMNS = 3000


def _vector_times(x: np.ndarray, M: np.ndarray) -> np.ndarray:
    """x @ M (x a 3-vector, M 3 × K) as products of at most _GEMV_COLUMNS columns each."""
    K = M.shape[1]
    if K <= _GEMV_COLUMNS:
        return x @ M
    return np.concatenate([x @ M[:, k:k + _GEMV_COLUMNS] for k in range(0, K, _GEMV_COLUMNS)])


def _frame_with_z(k: np.ndarray) -> np.ndarray:
    """A rotation matrix whose third column is the unit vector along ``k``."""
    z = np.asarray(k, float) / np.linalg.norm(k)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _cross(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Column-wise x × y of two 3 × N arrays."""
    return np.stack([x[1] * y[2] - x[2] * y[1], x[2] * y[0] - x[0] * y[2],
                     x[0] * y[1] - x[1] * y[0]])
