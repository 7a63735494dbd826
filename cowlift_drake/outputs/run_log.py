"""The run log of a transport: signals sampled in C++ by a ``VectorLogSink``, tabled afterwards.

:class:`RunLogger` adds to a builder a ``Multiplexer`` of the loop's vector signals and one
``VectorLogSink`` that samples it every ``period_s`` (and on a forced publish), so logging costs
no Python call while the loop runs. :meth:`RunLogger.table` turns the log into the columns of
:data:`LOG_COLUMNS`; the TCP position is computed there from the logged joint positions by forward
kinematics (``p_WT(q)``, m), which is exactly what the station's ``tcp.pose`` reports for the same
``q``, and the TCP speed is ``‖v_WT(q, q̇)‖`` from the logged joint positions and velocities
(m/s), exactly what the station's ``tcp.velocity`` reports for the same state. Both are computed
afterwards rather than logged from the station's Python kinematics outputs: each would cost a
Python call per sample while the loop runs.
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame, ModelInstanceIndex
from pydrake.systems.framework import DiagramBuilder, OutputPort, TriggerType
from pydrake.systems.primitives import Multiplexer, VectorLogSink

#: Columns of the run log (one row per ``simulation.log_period_s``).
LOG_COLUMNS = (
    ["t_s", "s_s", "progress", "sigma", "sigma_law", "rho_N"]
    + [f"q{i}_rad" for i in range(1, 7)]
    + [f"qd{i}_rad" for i in range(1, 7)]
    + ["tcp_x_m", "tcp_y_m", "tcp_z_m", "tcp_speed_m_s"]
    + ["f_x_N", "f_y_N", "f_z_N"]
    + ["human_fx_N", "human_fy_N", "human_fz_N", "fault", "stop"]
)

#: The logged signals, in multiplexer order, with their sizes.
SIGNALS = (("s", 1), ("progress", 1), ("sigma", 1), ("sigma_law", 1), ("rho", 1), ("q", 6),
           ("q_d", 6), ("v", 6), ("wrench", 6), ("human_force", 3), ("fault", 1),
           ("stop", 1))


class RunLogger:
    """Samples the closed loop every ``period_s`` (s) into rows of :data:`LOG_COLUMNS`.

    Signals (connect each with :meth:`connect`): ``s``, ``progress``, ``sigma`` (applied),
    ``sigma_law`` (the sigmoid's output), ``rho`` (N), ``q`` (6, rad), ``q_d`` (6, rad),
    ``v`` (6, measured joint velocities, rad/s), ``wrench`` (6, compensated ``[τ; f]``, world,
    N·m and N; the force is logged), ``human_force`` (3, N), ``fault``, ``stop`` (the protective
    stop's cause code, 0 = not tripped; :data:`~cowlift_drake.systems.protective_stop.CAUSES`).
    ``plant``/``robot``/``tcp_frame`` give the forward kinematics of the TCP columns.
    """

    def __init__(self, builder: DiagramBuilder, period_s: float, plant: MultibodyPlant,
                 robot: ModelInstanceIndex, tcp_frame: Frame, name: str = "logger"):
        sizes = [size for _, size in SIGNALS]
        self._mux = builder.AddNamedSystem(f"{name}_signals", Multiplexer(sizes))
        self.sink = builder.AddNamedSystem(name, VectorLogSink(
            sum(sizes), {TriggerType.kForced, TriggerType.kPeriodic}, period_s))
        builder.Connect(self._mux.get_output_port(), self.sink.get_input_port())
        self._index = {name: i for i, (name, _) in enumerate(SIGNALS)}
        self._plant = plant
        self._robot = robot
        self._tcp = tcp_frame
        self._plant_context = plant.CreateDefaultContext()

    def connect(self, builder: DiagramBuilder, signal: str, source: OutputPort) -> None:
        builder.Connect(source, self._mux.get_input_port(self._index[signal]))

    def clear(self, root_context) -> None:
        """Forget every sample taken so far."""
        self.sink.GetMutableLog(self.sink.GetMyMutableContextFromRoot(root_context)).Clear()

    def sample_now(self, root_context) -> None:
        """Take one sample at the context's current time (a forced publish)."""
        self.sink.ForcedPublish(self.sink.GetMyContextFromRoot(root_context))

    def table(self, root_context) -> dict[str, np.ndarray]:
        """The log as columns of :data:`LOG_COLUMNS` (1-D arrays of equal length)."""
        log = self.sink.GetLog(self.sink.GetMyContextFromRoot(root_context))
        t = np.asarray(log.sample_times(), dtype=float)
        data = np.asarray(log.data(), dtype=float).reshape(-1, t.size)
        offsets = np.cumsum([0] + [size for _, size in SIGNALS])
        sig = {name: data[offsets[i]:offsets[i + 1]] for i, (name, _) in enumerate(SIGNALS)}
        tcp = np.zeros((3, t.size))
        speed = np.zeros(t.size)
        for k in range(t.size):
            self._plant.SetPositions(self._plant_context, self._robot, sig["q"][:, k])
            self._plant.SetVelocities(self._plant_context, self._robot, sig["v"][:, k])
            tcp[:, k] = self._tcp.CalcPoseInWorld(self._plant_context).translation()
            v_WT = self._tcp.CalcSpatialVelocityInWorld(self._plant_context).translational()
            speed[k] = float(np.linalg.norm(v_WT))
        rows = np.vstack([t, sig["s"], sig["progress"], sig["sigma"], sig["sigma_law"], sig["rho"],
                          sig["q"], sig["q_d"], tcp, speed, sig["wrench"][3:],
                          sig["human_force"], sig["fault"], sig["stop"]])
        return {c: rows[i].copy() for i, c in enumerate(LOG_COLUMNS)}
