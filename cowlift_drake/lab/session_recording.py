"""``cowlift session ... --bids BIDS_ROOT``: the session records its own streams and ends with the
EEG-BIDS export of the participant (:mod:`cowlift_drake.lab.bids_export`).

While the session runs, a recorder thread (:func:`cowlift_drake.lab.lsl_record.record_xdf`,
the recorder of ``cowlift record-lsl``) writes the session's streams — the markers, the robot
stream, with ``--simulate`` the synthetic EEG and EDA, and any ``--record-stream NAME`` (the lab's
EEG and EDA devices on ``--hardware``) — to ``<participant>/recordings/run-<k>.xdf`` (k = 1, 2, …
per run of the command: a resumed session adds a file, and the export takes them all as the
segments of one session). The session waits for the recorder before its first marker
(``lsl.wait_for_recorder_s`` at least :data:`RECORDER_WAIT_S`). When every step is complete the
recorder is stopped and the participant is exported into ``BIDS_ROOT`` (other participants
already there are kept).
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

from cowlift_drake.analysis.xdf.reader import XdfStreams
from cowlift_drake.lab.bids_export import export_bids
from cowlift_drake.lab.lsl_record import record_xdf
from cowlift_drake.lab.protocol import SessionError, SessionProtocol

RECORDER_WAIT_S = 60.0
RECORDINGS = "recordings"


def with_recorder_wait(protocol: SessionProtocol) -> SessionProtocol:
    """``protocol`` with ``lsl.wait_for_recorder_s`` ≥ :data:`RECORDER_WAIT_S` [s]."""
    lsl = protocol.lsl
    if lsl.wait_for_recorder_s >= RECORDER_WAIT_S:
        return protocol
    return dataclasses.replace(protocol, lsl=dataclasses.replace(
        lsl, wait_for_recorder_s=RECORDER_WAIT_S))


def session_streams(protocol: SessionProtocol, simulate: bool,
                    extra: Sequence[str] = ()) -> list[str]:
    """The stream names the session's recorder records (module docstring)."""
    names = [protocol.lsl.marker_stream]
    if protocol.lsl.robot_stream:
        names.append(protocol.lsl.robot_stream)
    if simulate:
        names += [protocol.simulate.eeg_stream, protocol.simulate.eda_stream]
    return [*names, *(n for n in extra if n not in names)]


def next_recording(folder: Path) -> Path:
    """``<folder>/recordings/run-<k>.xdf`` with the first k not used yet."""
    k = 1
    while (folder / RECORDINGS / f"run-{k}.xdf").exists():
        k += 1
    return folder / RECORDINGS / f"run-{k}.xdf"


def run_recorded(session, *, simulate: bool, bids_root: Path, record_streams: Sequence[str] = (),
                 eeg_stream: str | None = None, eda_stream: str | None = None,
                 run: Callable[[], int], say: Callable[[str], None] = print) -> int:
    """Run ``run()`` (the session) with the recorder thread, then export to ``bids_root``
    (module docstring); returns the session's exit code.

    Raises:
        SessionError: the recorder failed (a stream not found, a full disk); what the session
            did is kept and the export is not made.
    """

    protocol = session.protocol
    names = session_streams(protocol, simulate, record_streams)
    xdf = next_recording(session.folder)
    stop = threading.Event()
    outcome: dict = {}

    def record() -> None:
        try:
            outcome["summary"] = record_xdf(xdf, names, stop=stop,
                                            resolve_timeout_s=protocol.lsl.wait_for_recorder_s)
        except Exception as exc:   # reported after the session, in one line
            outcome["error"] = exc

    thread = threading.Thread(target=record, name="session-recorder", daemon=True)
    thread.start()
    try:
        code = run()
    finally:
        stop.set()
        thread.join(timeout=120)
    if "error" in outcome:
        raise SessionError(f"--bids: the recorder of {', '.join(names)} failed "
                           f"({outcome['error']}); the session's steps are kept, nothing "
                           "exported") from None
    say(f"recorded {xdf}")
    if code != 0:
        return code
    if simulate:
        eeg_stream = eeg_stream or protocol.simulate.eeg_stream
        eda_stream = eda_stream or protocol.simulate.eda_stream
    files = sorted((session.folder / RECORDINGS).glob("run-*.xdf"))
    export_bids([session.folder], files, bids_root, XdfStreams(
        eeg_stream=eeg_stream, eda_stream=eda_stream, marker_stream=protocol.lsl.marker_stream),
        robot_stream=protocol.lsl.robot_stream or None, progress=say)
    return 0
