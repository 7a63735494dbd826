"""Benchmark: real-time factor of a full closed-loop transport on the simulated station.

In one run, for transport 1 of the default scenario: simulated time / wall time of the whole
closed loop (station: discrete MultibodyPlant at 4 ms with PD + gravity feed-forward; FT model;
wrench compensation; sigmoid; scaled trajectory source at 250 Hz; simulated partner; logger) in
``dmp`` (σ ≡ 1) and ``dmp_v`` (σ from the partner's force), median over ``--repeats``; beside it,
the bare plant with no controller, and the station tracking the same trajectory from a C++
``TrajectorySource`` (the floor any loop that moves this plant has), as the peers. The
controller tick cost (sigmoid + trajectory source + compensation) is measured by
``benchmarks/execution_tick.py``. Target: real-time factor ≥ 10. Writes
``benchmarks/results/execution.json``.

Run: ``.venv/bin/python -m benchmarks.execution [--repeats 3]``. Not a test.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from benchmarks._common import machine, write_json
from cowlift_drake.execution import run_transport
from cowlift_drake.paths import DEFAULT_SCENARIO
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import load_scenario
from cowlift_drake.station.simulated import MakeStation, set_initial_configuration
from cowlift_drake.workcell import process_workcell_directives


def bare_plant_rtf(scenario, q0, duration_s: float) -> float:
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(scenario.plant,
        builder)
    process_workcell_directives(plant, Parser(plant), scenario.directives,
                                packages=scenario.packages)
    plant.Finalize()
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    pc = plant.GetMyMutableContextFromRoot(ctx)
    plant.get_actuation_input_port().FixValue(pc, np.zeros(plant.num_actuators()))
    plant.SetPositions(pc, q0)
    sim = Simulator(diagram, ctx)
    sim.Initialize()
    t0 = time.perf_counter()
    sim.AdvanceTo(duration_s)
    return duration_s / (time.perf_counter() - t0)


def moving_station_rtf(scenario, planned, duration_s: float) -> float:
    """The station tracking the planned trajectory from a C++ ``TrajectorySource`` (no Python
    system at run time: the force applier's input is fixed, so it runs once): the
    floor of any closed loop that moves this plant."""
    traj = planned.timed.trajectory
    ts = np.arange(0.0, traj.end_time(), scenario.simulation.controller_period_s)
    command = PiecewisePolynomial.FirstOrderHold(ts, np.column_stack([traj.value(t) for t in ts]))
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeStation(scenario))
    src = builder.AddSystem(TrajectorySource(command))
    builder.Connect(src.get_output_port(), station.GetInputPort("robot.position_commanded"))
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    # A fixed input is never invalidated, so the force applier runs once, not every step.
    station.GetInputPort("human.handle_spatial_force").FixValue(
        station.GetMyMutableContextFromRoot(ctx), np.zeros(6))
    set_initial_configuration(station, ctx, traj.value(0).ravel())
    sim = Simulator(diagram, ctx)
    sim.Initialize()
    duration_s = min(duration_s, float(traj.end_time()))
    t0 = time.perf_counter()
    sim.AdvanceTo(duration_s)
    return duration_s / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    scenario = load_scenario(DEFAULT_SCENARIO)
    planner = TransportPlanner(scenario)
    planned = planner.plan(0, "dmp")
    result = {"workload": "transport 1 of the default scenario, whole closed loop",
              "repeats": args.repeats}
    for mode in ("dmp", "dmp_v"):
        runs = [run_transport(scenario, planned, mode) for _ in range(args.repeats)]
        rtf = [r.duration_s / r.wall_time_s for r in runs]
        result[mode] = {"simulated_s": runs[0].duration_s,
                        "median_wall_s": statistics.median(r.wall_time_s for r in runs),
                        "median_real_time_factor": statistics.median(rtf)}
    bare = [bare_plant_rtf(scenario, planned.query.q_start, 12.0) for _ in range(args.repeats)]
    result["bare_plant"] = {"median_real_time_factor": statistics.median(bare)}
    moving = [moving_station_rtf(scenario, planned, 9.0) for _ in range(args.repeats)]
    result["moving_station_cpp_command"] = {"median_real_time_factor": statistics.median(moving)}
    result["loop_vs_bare_plant"] = (result["dmp_v"]["median_real_time_factor"]
                                    / result["bare_plant"]["median_real_time_factor"])
    result["target_real_time_factor"] = 10.0
    result["machine"] = machine()
    path = write_json("execution.json", result)
    print(f"RTF dmp {result['dmp']['median_real_time_factor']:.1f}, dmp_v "
          f"{result['dmp_v']['median_real_time_factor']:.1f}, bare plant "
          f"{result['bare_plant']['median_real_time_factor']:.1f}, station moving under a C++ "
          f"command {result['moving_station_cpp_command']['median_real_time_factor']:.1f} "
          f"(loop/bare "
          f"{result['loop_vs_bare_plant']:.2f}); wrote {path}")


if __name__ == "__main__":
    main()
