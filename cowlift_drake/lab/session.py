"""``cowlift session SESSION.yaml --participant ID``: one participant's protocol, step by step.

Steps, in order (ids as in ``--repeat``): ``rest`` (the timed seated baseline), ``teaching`` (the
demonstration; the DMP learned, timed and collision-checked on the spot), then for every mode in
the participant's order ``<mode>_t<trial>`` (one transport each) and ``questionnaire_<mode>``,
and ``ranking`` when the protocol has all four modes.

The participant's folder ``<out>/<participant>/`` holds:

- ``session.json``: the mode order (drawn from ``(seed, participant)`` and written before the
  first motion, never redrawn), the step list, every run of the command and every repetition
  with its reason; rewritten atomically after each step,
- ``steps/<id>/``: the step's files (``rest.json``; ``demo.csv`` and ``teaching.json``; a
  transport's ``log.csv``, ``summary.json`` and ``transport.json`` with its LSL start and end,
  on hardware after a return to the pick also ``return.json``, ``return_log.csv`` and
  ``return_summary.json`` (:mod:`cowlift_drake.lab.return_motion`); ``questionnaire.csv``),
  all written atomically (:mod:`cowlift_drake.fileio`), then
  ``done.json`` — a step is complete exactly when its ``done.json`` exists,
- ``repeats/<id>.<n>/``: a completed step moved aside by ``--repeat <id> --reason TEXT``,
- ``physio/run<N>_eeg.csv``, ``run<N>_eda.csv`` (``--simulate``): the synthetic signals streamed.

An interrupted session (Ctrl-C, a crash, a kill) resumes at the first step without ``done.json``;
a completed step is never run or written again unless repeated on purpose. Every run pushes
``session_start`` on the marker stream (:mod:`cowlift_drake.lab.markers`), so a phase left open by
the interruption is dropped by the analysis.

Terminal input (confirmations and the questionnaire) is read line by line from a text stream
(stdin by default), so a session is scriptable.
"""

from __future__ import annotations

import json
import re
import shutil
import sys
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from cowlift_drake.devices.record_demo import RecorderParams, record_demo
from cowlift_drake.dmp.demo import load_demo, save_demo
from cowlift_drake.execution import run_transport
from cowlift_drake.fileio import write_csv_atomic, write_json_atomic
from cowlift_drake.lab.lsl_outlets import MarkerOutlet, RobotOutlet, local_clock
from cowlift_drake.lab.protocol import SessionError, SessionProtocol
from cowlift_drake.lab.questionnaire_entry import (
    COLUMNS,
    ask_mode_questionnaire,
    ask_ranking,
    template_rows,
)
from cowlift_drake.lab.return_motion import RETURN_MODE, ReturnRefused, plan_return, run_return
from cowlift_drake.lab.simulated_physio import SyntheticPhysioStreamer
from cowlift_drake.link.config import hardware_config
from cowlift_drake.link.run import robot_offset, run_hardware_transport, summarize_hardware
from cowlift_drake.modes import MODE_NAMES, mode_label, planner_of
from cowlift_drake.outputs.run_log import LOG_COLUMNS
from cowlift_drake.planning.transport import TransportPlanner
from cowlift_drake.scenario import load_scenario
from cowlift_drake.systems.robot_stream import RobotStreamPublisher
from cowlift_drake.workcell import build_workcell_model

PARTICIPANT_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")
SESSION_FILE = "session.json"
DONE_FILE = "done.json"


@dataclass(frozen=True)
class Step:
    """One step of the protocol."""

    id: str
    kind: str            # rest | teaching | transport | questionnaire | ranking
    mode: str = ""
    trial: int = 0


def draw_order(protocol: SessionProtocol, participant: str) -> list[str]:
    """The participant's mode order: a permutation of ``protocol.modes`` drawn from
    ``numpy.random.default_rng([seed, crc32(participant)])`` (reproducible, independent per
    participant)."""
    rng = np.random.default_rng([protocol.seed, zlib.crc32(participant.encode())])
    return [protocol.modes[i] for i in rng.permutation(len(protocol.modes))]


def protocol_steps(protocol: SessionProtocol, order: list[str]) -> list[Step]:
    """The steps for mode ``order`` (module docstring)."""
    steps = [Step("rest", "rest"), Step("teaching", "teaching")]
    for mode in order:
        steps += [Step(f"{mode}_t{k}", "transport", mode, k)
                  for k in range(1, protocol.transports_per_mode + 1)]
        steps.append(Step(f"questionnaire_{mode}", "questionnaire", mode))
    if set(order) == set(MODE_NAMES) and protocol.questionnaire == "terminal":
        steps.append(Step("ranking", "ranking"))
    return steps


class Terminal:
    """Prompts on ``out``, answers read line by line from ``inp``."""

    def __init__(self, inp: TextIO | None = None, out: TextIO | None = None):
        self.inp = inp if inp is not None else sys.stdin
        self.out = out if out is not None else sys.stdout

    def say(self, text: str) -> None:
        """Print one line."""
        print(text, file=self.out, flush=True)

    def ask(self, prompt: str) -> str:
        """Print ``prompt`` and read one line (EOF: :class:`SessionError`)."""
        print(prompt, file=self.out, flush=True)
        line = self.inp.readline()
        if not line:
            raise SessionError(f"input ended while waiting for: {prompt.strip()}")
        return line.rstrip("\n")


class Session:
    """One participant's session (module docstring); :meth:`run` runs the undone steps."""

    def __init__(self, protocol: SessionProtocol, participant: str, *, hardware: bool = False,
                 terminal: Terminal | None = None, scenario_overrides=None):
        if not PARTICIPANT_ID.fullmatch(participant):
            raise SessionError(f"--participant {participant!r}: expected letters, digits, '_' "
                               "or '-' (a folder name and a marker field)")
        self.protocol = protocol
        self.participant = participant
        self.hardware = hardware
        self.term = terminal or Terminal()
        self.folder = protocol.out / participant
        self.overrides = scenario_overrides
        self._scenario = None
        self._plans: dict[str, object] = {}
        self._transport_planner = None
        self.markers = None
        self.robot = None
        self.physio = None

    # ---- the participant's folder ------------------------------------------------------------

    def step_dir(self, step_id: str) -> Path:
        """The folder of step ``step_id``."""
        return self.folder / "steps" / step_id

    def is_done(self, step_id: str) -> bool:
        """Whether step ``step_id`` is complete (its ``done.json`` exists)."""
        return (self.step_dir(step_id) / DONE_FILE).is_file()

    def _load_or_create_state(self) -> dict:
        path = self.folder / SESSION_FILE
        if path.is_file():
            try:
                state = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, json.JSONDecodeError) as exc:
                raise SessionError(f"{path}: unreadable session state ({exc})") from None
            if sorted(state.get("order", [])) != sorted(self.protocol.modes):
                raise SessionError(
                    f"{path}: this participant's session has the modes {state.get('order')}, "
                    f"but {self.protocol.source} lists {list(self.protocol.modes)}; use another "
                    "--participant or the session file it was started with")
            return state
        order = draw_order(self.protocol, self.participant)
        state = {"participant": self.participant, "session_file": str(self.protocol.source),
                 "seed": self.protocol.seed, "order": order,
                 "steps": [s.id for s in protocol_steps(self.protocol, order)],
                 "runs": [], "repeats": []}
        write_json_atomic(path, state)   # the order, before any motion
        return state

    def _save_state(self, state: dict) -> None:
        state["done"] = [s for s in state["steps"] if self.is_done(s)]
        write_json_atomic(self.folder / SESSION_FILE, state)

    # ---- running ---------------------------------------------------------------------------

    def run(self, repeat: str | None = None, reason: str | None = None,
            simulate: bool = False) -> int:
        """Run every undone step (after moving ``repeat`` aside, if given); 0 when all steps
        are complete."""

        state = self._load_or_create_state()
        order = state["order"]
        steps = protocol_steps(self.protocol, order)
        if [s.id for s in steps] != state["steps"]:
            raise SessionError(
                f"{self.folder / SESSION_FILE}: this participant's steps {state['steps']} are not "
                f"those {self.protocol.source} gives now ({[s.id for s in steps]}); the session "
                "file changed since the session started")
        by_id = {s.id: s for s in steps}
        if repeat is not None:
            self._move_aside(state, by_id, repeat, reason)
        todo = [s for s in steps if not self.is_done(s.id)]
        self.term.say(f"session {self.participant}: mode order {', '.join(order)}; "
                      f"{len(steps) - len(todo)} of {len(steps)} steps done")
        if not todo:
            self.term.say("nothing to do: every step is complete (--repeat STEP --reason TEXT "
                          "to repeat one)")
            return 0
        lsl = self.protocol.lsl
        self.markers = MarkerOutlet(lsl.marker_stream, source_id=f"{lsl.marker_stream}")
        if lsl.robot_stream:
            self.robot = RobotOutlet(lsl.robot_stream, source_id=f"{lsl.robot_stream}")
        if simulate:

            sim = self.protocol.simulate
            self.physio = SyntheticPhysioStreamer(
                sim.eeg_stream, sim.eda_stream, eeg_rate_hz=sim.eeg_rate_hz,
                eda_rate_hz=sim.eda_rate_hz,
                seed=sim.seed + zlib.crc32(self.participant.encode()) % 1000)
        if lsl.wait_for_recorder_s > 0:
            outlets = [self.markers.outlet] + ([self.robot.outlet] if self.robot else [])
            ok = all(o.wait_for_consumers(lsl.wait_for_recorder_s) for o in outlets)
            if self.physio is not None:
                ok = self.physio.wait_for_consumers(lsl.wait_for_recorder_s) and ok
            self.term.say("recorder connected" if ok else
                          f"warning: no recorder on the streams after {lsl.wait_for_recorder_s:g} "
                          "s; markers go out unrecorded")
        run_index = len(state["runs"]) + 1
        state["runs"].append({"run": run_index, "started_utc": _utc(),
                              "lsl_start_s": local_clock(),
                              "mode": "hardware" if self.hardware else "simulate"})
        self._save_state(state)
        if self.physio is not None:
            self.physio.start()
        try:
            self.markers.push("session_start", participant=self.participant,
                              order=",".join(order), run=run_index)
            for step in todo:
                self._run_step(step, steps, run_index)
                self._save_state(state)
            self.markers.push("session_end", participant=self.participant)
        finally:
            if self.physio is not None:
                self.physio.stop()
                self.physio.write_csv(self.folder / "physio", f"run{run_index}_")
        self.term.say(f"session {self.participant}: complete ({self.folder})")
        return 0

    def _move_aside(self, state: dict, by_id: dict, step_id: str, reason: str | None) -> None:
        if step_id not in by_id:
            raise SessionError(f"--repeat {step_id!r}: not a step of this session (steps: "
                               f"{', '.join(by_id)})")
        if not reason or not reason.strip():
            raise SessionError(f"--repeat {step_id}: give the reason with --reason TEXT")
        if not self.is_done(step_id):
            raise SessionError(f"--repeat {step_id}: the step is not complete yet (it runs "
                               "anyway when the session resumes)")
        n = 1 + sum(1 for r in state["repeats"] if r["step"] == step_id)
        target = self.folder / "repeats" / f"{step_id}.{n}"
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(self.step_dir(step_id)), str(target))
        state["repeats"].append({"step": step_id, "reason": reason.strip(), "utc": _utc(),
                                 "moved_to": str(target.relative_to(self.folder))})
        self._save_state(state)
        self.term.say(f"repeating {step_id} (reason: {reason.strip()}); the previous one is "
                      f"kept in {target}")

    def _confirm(self, text: str) -> None:
        if self.protocol.confirm:
            self.term.ask(f"{text} — press Enter to start")
        else:
            self.term.say(text)

    def _run_step(self, step: Step, steps: list[Step], run_index: int) -> None:
        folder = self.step_dir(step.id)
        if folder.exists():   # an interrupted attempt: its partial files are not kept
            shutil.rmtree(folder)
        folder.mkdir(parents=True)
        started = _utc()
        if step.kind == "rest":
            files = self._rest(folder)
        elif step.kind == "teaching":
            files = self._teaching(folder)
        elif step.kind == "transport":
            files = self._transport(step, steps, folder)
        elif step.kind == "questionnaire":
            files = self._questionnaire(step, folder)
        else:
            files = self._ranking(folder, [s.mode for s in steps if s.kind == "questionnaire"])
        write_json_atomic(folder / DONE_FILE, {"step": step.id, "run": run_index,
                                               "started_utc": started, "ended_utc": _utc(),
                                               "files": files})
        self.term.say(f"step {step.id}: done")

    # ---- the steps --------------------------------------------------------------------------

    def _phase(self, phase: str) -> None:
        if self.physio is not None:
            self.physio.set_phase(phase)

    def _rest(self, folder: Path) -> list[str]:
        rest_s = self.protocol.rest_s
        self._confirm(f"step rest: the participant sits still and relaxed for {rest_s:g} s")
        self._phase("rest")
        _, t0 = self.markers.push("rest_start")
        end = time.monotonic() + rest_s
        while (left := end - time.monotonic()) > 0:
            time.sleep(min(left, 0.05))
        _, t1 = self.markers.push("rest_end")
        self._phase("idle")
        write_json_atomic(folder / "rest.json", {"lsl_start_s": t0, "lsl_end_s": t1,
                                                 "duration_s": t1 - t0})
        return ["rest.json"]

    def scenario(self):
        """The protocol's scenario (loaded once, with the overrides)."""
        if self._scenario is None:

            self._scenario = load_scenario(self.protocol.scenario, overrides=self.overrides)
        return self._scenario

    def _teaching(self, folder: Path) -> list[str]:

        scenario = self.scenario()
        self._confirm("step teaching: one kinesthetic demonstration of the transport")
        _, t0 = self.markers.push("teaching_start")
        if self.hardware:
            demo = self._record_demo(scenario)
        else:   # the simulated partner's demonstration: the scenario's
            demo = load_demo(scenario.demo_path)
        _, t1 = self.markers.push("teaching_end")
        # the DMP learned and checked (timing, collision) on the spot: a refused plan raises
        planned = TransportPlanner(scenario, demo=demo).plan(self._transport_index(), "dmp")
        save_demo(folder / "demo.csv", demo)
        write_json_atomic(folder / "teaching.json", {
            "lsl_start_s": t0, "lsl_end_s": t1, "demo_samples": demo.n_samples,
            "demo_duration_s": demo.duration_s, "dmp_plan": planned.summary()})
        self.term.say(f"  DMP learned and checked: {planned.duration_s:.2f} s, collision free")
        return ["demo.csv", "teaching.json"]

    def _record_demo(self, scenario):

        model = build_workcell_model(scenario.directives, packages=scenario.packages)
        n = model.plant.num_positions(model.robot)
        names = [model.plant.get_joint(j).name() for j in
                 model.plant.GetJointIndices(model.robot)
                 if model.plant.get_joint(j).num_positions() == 1][:n]
        demo, _ = record_demo(hardware_config(scenario), n, RecorderParams(),
                              joint_names=names, log=lambda t: self.term.say(f"  {t}"))
        return demo

    def _transport_index(self) -> int:
        scenario = self.scenario()
        if self.protocol.transport > len(scenario.transports):
            raise SessionError(f"{self.protocol.source}: transport: {self.protocol.transport} "
                               f"but {scenario.source} has {len(scenario.transports)}")
        return self.protocol.transport - 1

    def _planner(self):
        """The transport planner of the participant's demonstration (built once)."""

        if self._transport_planner is None:
            demo_file = self.step_dir("teaching") / "demo.csv"
            if not self.is_done("teaching"):
                raise SessionError(f"{self.folder}: the teaching step is not complete")
            self._transport_planner = TransportPlanner(self.scenario(),
                                                       demo=load_demo(demo_file))
        return self._transport_planner

    def _plan(self, mode: str):
        planner = planner_of(mode)
        if planner not in self._plans:
            self._plans[planner] = self._planner().plan(
                self._transport_index(), planner, seed=self.protocol.seed)
        return self._plans[planner]

    def _transport(self, step: Step, steps: list[Step], folder: Path) -> list[str]:

        scenario = self.scenario()
        planned = self._plan(step.mode)
        last = max(s.trial for s in steps if s.kind == "transport" and s.mode == step.mode)
        where = (" (a robot away from the plan's start is first brought back to it)"
                 if self.hardware else "")
        self._confirm(f"step {step.id}: transport {step.trial} of {last} in mode {step.mode}"
                      f"{where}")
        files: list[str] = []
        if self.hardware:
            files = self._return_to_pick(step, planned, folder)
            if files:
                self._confirm(f"step {step.id}: the robot is at the pick; the partner takes "
                              "the part")
        if step.trial == 1:
            self.markers.push("mode_start", mode=step.mode)
        stream = (RobotStreamPublisher(self.robot.sink, scenario.simulation.scaling_period_s)
                  if self.robot is not None else None)
        self.term.say(f"  transport {step.mode} trial {step.trial}: started")
        self._phase(step.mode)
        _, t0 = self.markers.push("transport_start", mode=step.mode, trial=step.trial)
        try:
            if self.hardware:

                run = run_hardware_transport(scenario, planned, step.mode, robot_stream=stream)
                summary = summarize_hardware(run, scenario)
            else:

                run = run_transport(scenario, planned, step.mode, robot_stream=stream)
                summary = run.summary
        finally:
            self._flush_robot()
        _, t1 = self.markers.push("transport_end", mode=step.mode, trial=step.trial,
                                  completed=int(run.completed))
        self._phase("idle")
        self._event_markers(run, t0, t1)
        if step.trial == last:
            self.markers.push("mode_end", mode=step.mode)
        write_csv_atomic(folder / "log.csv", LOG_COLUMNS,
                         np.column_stack([run.log[c] for c in LOG_COLUMNS]))
        write_json_atomic(folder / "summary.json", summary)
        write_json_atomic(folder / "transport.json", {
            "mode": step.mode, "trial": step.trial, "lsl_start_s": t0, "lsl_end_s": t1,
            "completed": bool(run.completed), "duration_s": run.duration_s,
            "protective_stop": run.protective_stop})
        self.term.say(f"  transport {step.mode} trial {step.trial}: "
                      f"{'completed' if run.completed else 'NOT completed'} in "
                      f"{run.duration_s:.2f} s")
        return [*files, "log.csv", "summary.json", "transport.json"]

    def _return_to_pick(self, step: Step, planned, folder: Path) -> list[str]:
        """On hardware, before a transport: bring the robot from where it stands to the plan's
        start (:mod:`cowlift_drake.lab.return_motion`) if it is farther than
        ``hardware.start_tolerance_rad``, after the experimenter's Enter (always asked: the
        motion is not one of the protocol's). Markers ``return_start``/``return_end`` (with the
        transport's mode and trial), the faults and protective stops of the return; files
        ``return.json``, ``return_log.csv``, ``return_summary.json`` (returned; none when the
        robot is already there). Raises :class:`~cowlift_drake.lab.return_motion.ReturnRefused`
        (no collision-free path: nothing moved) or :class:`SessionError` (the return did not
        complete); the step stays undone, the session resumable."""

        scenario = self.scenario()
        q0 = planned.timed.trajectory.value(0).ravel()
        q, joint, err = robot_offset(scenario, q0)
        tolerance = hardware_config(scenario).start_tolerance_rad
        if err <= tolerance:
            return []
        self.term.say(f"step {step.id}: the robot is away from the pick (joint {joint + 1} off "
                      f"by {err:.3f} rad > hardware.start_tolerance_rad = {tolerance:g}); "
                      "planning the return")
        try:
            back = plan_return(self._planner(), q, self._transport_index(),
                               seed=self.protocol.seed)
        except ReturnRefused as exc:
            self.markers.push("fault", source="return", cause="no_path", mode=step.mode,
                              trial=step.trial)
            raise ReturnRefused(f"step {step.id}: {exc}") from None
        self.term.ask(f"step {step.id}: return to the pick: {back.duration_s:.2f} s along a "
                      "collision-checked path at its planned speed (σ ≡ 1: nobody holds the "
                      "part; protective stop armed); clear the robot's way — press Enter to "
                      "move the robot")
        stream = (RobotStreamPublisher(self.robot.sink, scenario.simulation.scaling_period_s)
                  if self.robot is not None else None)
        self.term.say(f"  return to the pick: moving ({RETURN_MODE} path, "
                      f"{len(back.path)} samples)")
        _, t0 = self.markers.push("return_start", mode=step.mode, trial=step.trial)
        try:
            run = run_return(scenario, back, robot_stream=stream)
        finally:
            self._flush_robot()
        _, t1 = self.markers.push("return_end", mode=step.mode, trial=step.trial,
                                  completed=int(run.completed))
        self._event_markers(run, t0, t1)
        write_csv_atomic(folder / "return_log.csv", LOG_COLUMNS,
                         np.column_stack([run.log[c] for c in LOG_COLUMNS]))
        write_json_atomic(folder / "return_summary.json", summarize_hardware(run, scenario))
        write_json_atomic(folder / "return.json", {
            "from_q_rad": [float(x) for x in q], "to_q_rad": [float(x) for x in q0],
            "plan": back.summary(), "lsl_start_s": t0, "lsl_end_s": t1,
            "completed": bool(run.completed), "duration_s": run.duration_s,
            "end_reason": run.end_reason, "protective_stop": run.protective_stop})
        if not run.completed:
            raise SessionError(
                f"step {step.id}: the return to the pick did not complete ({run.end_reason}"
                f"{': ' + run.end_detail if run.end_detail else ''}); the transport was not "
                f"started (the return's log: {folder / 'return_log.csv'}, replaced when the step runs again); resume the session when the cell "
                "is ready: it plans the return again from where the robot stands")
        self.term.say(f"  return to the pick: done in {run.duration_s:.2f} s")
        return ["return.json", "return_log.csv", "return_summary.json"]

    def _flush_robot(self) -> None:
        """Push the robot samples still buffered (:meth:`RobotOutlet.flush`) after a run."""
        if self.robot is not None:
            self.robot.flush()

    def _event_markers(self, run, t0: float, t1: float) -> None:
        """``fault`` and ``protective_stop`` markers at their instants: controller time t (s)
        maps to ``t0 + t (t1 − t0) / T`` on the LSL clock (T the run's controller time; on
        hardware t1 − t0 ≈ T, simulated runs are faster than real time)."""
        log = run.log
        span = float(log["t_s"][-1]) if log["t_s"].size else 0.0
        scale = (t1 - t0) / span if span > 0 else 0.0
        rises = np.flatnonzero(np.diff(np.concatenate([[0.0], log["fault"]])) > 0.5)
        for k in rises:
            self.markers.push("fault", t0 + float(log["t_s"][k]) * scale, source="ft",
                              cause="sensor_fault")
        trip = run.protective_stop
        if trip is not None:
            self.markers.push("protective_stop", t0 + float(trip["t_s"]) * scale,
                              cause=trip["cause"])

    def _questionnaire(self, step: Step, folder: Path) -> list[str]:
        label = mode_label(step.mode)
        path = folder / "questionnaire.csv"
        if self.protocol.questionnaire == "template":
            write_csv_atomic(path, COLUMNS, template_rows(self.participant, label),
                             lineterminator="\n")
            self.term.say(f"step {step.id}: template {path} (fill in the responses later)")
            return ["questionnaire.csv"]
        self.term.say(f"step {step.id}: the questionnaire for mode {step.mode} ({label})")
        self.markers.push("questionnaire_start", mode=step.mode)
        rows = ask_mode_questionnaire(self.participant, label, self.term.ask, self.term.say)
        self.markers.push("questionnaire_end", mode=step.mode)
        write_csv_atomic(path, COLUMNS, rows, lineterminator="\n")
        return ["questionnaire.csv"]

    def _ranking(self, folder: Path, modes: list[str]) -> list[str]:
        rows = ask_ranking(self.participant, [mode_label(m) for m in modes], self.term.ask,
                           self.term.say)
        write_csv_atomic(folder / "questionnaire.csv", COLUMNS, rows, lineterminator="\n")
        return ["questionnaire.csv"]


def _utc() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
