"""FANUC RMI (Remote Motion Interface): the few requests the Stream Motion bridge makes.

JSON objects on TCP, one per line ending CR LF (REFERENCE.md §7; facts from FANUC's public
driver and airo-fanuc). A session starts on the controller's RMI port (16001) with
``{"Communication": "FRC_Connect"}``, answered with a ``PortNumber`` to reconnect to; every
later request goes there. A reply echoes the request's identifier key (``Communication``,
``Command`` or ``Instruction``) and carries ``ErrorID`` (0 = ok).

Requests used here: ``FRC_Initialize`` (``GroupMask``), ``FRC_Reset``, ``FRC_Abort``,
``FRC_ReadJointAngles`` (``Group``; reply ``JointAngle`` {J1..J9} in degrees, 0.001°
resolution, J3 coupled to J2, and ``TimeTag``), ``FRC_Disconnect``, and the instruction
``FRC_Call`` (``ProgramName``, ``SequenceID``), whose reply may come only when the program ends:
:meth:`RmiClient.call_program` sends it **without waiting** (a client that waits hangs).

``FRC_GetStatus`` (reply: ``ServoReady``, ``TPMode``, ``RMIMotionStatus``, ``ProgramStatus``,
``SingleStepMode``, ``NumberUTool``, ``NextSequenceID``, ``NumberUFrame``, ``Override``; FANUC's
driver, ``rmi/packets.hpp``) gives the SequenceID the controller expects of the next
instruction: an instruction with another one is dropped without a reply, and the id persists
across sessions (airo-fanuc), so :meth:`RmiClient.call_program` takes it from there.
"""

from __future__ import annotations

import json
import socket
import time

from cowlift_drake.errors import CowliftError

__all__ = ["RmiClient", "RmiError", "decode_line", "encode_line"]


class RmiError(CowliftError):
    """RMI failed: no connection, a timeout, a malformed reply or a non-zero ``ErrorID``."""


def encode_line(obj: dict) -> bytes:
    """One RMI packet: compact JSON and CR LF."""
    return json.dumps(obj, separators=(",", ":")).encode() + b"\r\n"


def decode_line(line: bytes) -> dict:
    """One received RMI packet (without its CR LF); :class:`RmiError` if not a JSON object."""
    try:
        obj = json.loads(line.decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RmiError(f"RMI: malformed packet {line[:80]!r}: {exc}") from None
    if not isinstance(obj, dict):
        raise RmiError(f"RMI: expected a JSON object, got {line[:80]!r}")
    return obj


class RmiClient:
    """A blocking RMI client (one request at a time; ``timeout_s`` per reply)."""

    def __init__(self, host: str, port: int = 16001, timeout_s: float = 2.0):
        self.host, self.port, self.timeout_s = host, int(port), float(timeout_s)
        self._sock: socket.socket | None = None
        self._buf = b""
        #: Replies that arrived while waiting for another one (e.g. a late ``FRC_Call``).
        self.unsolicited: list[dict] = []

    # ---- transport ------------------------------------------------------------------------
    def _open(self, port: int) -> socket.socket:
        try:
            return socket.create_connection((self.host, port), timeout=self.timeout_s)
        except OSError as exc:
            raise RmiError(f"RMI: cannot connect to {self.host}:{port}: {exc}") from None

    def _send(self, obj: dict) -> None:
        assert self._sock is not None
        try:
            self._sock.sendall(encode_line(obj))
        except OSError as exc:
            raise RmiError(f"RMI: sending {obj}: {exc}") from None

    def _read(self, key: str, name: str) -> dict:
        """The next reply with ``obj[key] == name`` (others are kept in :attr:`unsolicited`)."""
        assert self._sock is not None
        deadline = time.monotonic() + self.timeout_s
        while True:
            while b"\r\n" in self._buf:
                line, self._buf = self._buf.split(b"\r\n", 1)
                if not line.strip():
                    continue
                obj = decode_line(line)
                if obj.get(key) == name:
                    error = obj.get("ErrorID", 0)
                    if error:
                        raise RmiError(f"RMI: {name} failed with ErrorID {error}")
                    return obj
                self.unsolicited.append(obj)
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise RmiError(f"RMI: no reply to {name} from {self.host}:{self.port} within "
                               f"{self.timeout_s:g} s")
            self._sock.settimeout(remaining)
            try:
                chunk = self._sock.recv(4096)
            except TimeoutError:
                continue
            except OSError as exc:
                raise RmiError(f"RMI: receiving the reply to {name}: {exc}") from None
            if not chunk:
                raise RmiError(f"RMI: the controller closed the connection (waiting for {name})")
            self._buf += chunk

    def request(self, key: str, name: str, **fields) -> dict:
        """Send ``{key: name, **fields}`` and return its reply."""
        self._send({key: name, **fields})
        return self._read(key, name)

    # ---- session --------------------------------------------------------------------------
    def connect(self) -> int:
        """``FRC_Connect`` on the RMI port, then reconnect to the port it names; returns it."""
        bootstrap = self._open(self.port)
        self._sock = bootstrap
        try:
            reply = self.request("Communication", "FRC_Connect")
        finally:
            bootstrap.close()
            self._sock, self._buf = None, b""
        port = reply.get("PortNumber")
        if not (isinstance(port, int) and 0 < port < 65536):
            raise RmiError(f"RMI: FRC_Connect reply without a valid PortNumber: {reply}")
        self._sock = self._open(port)
        return port

    def initialize(self) -> None:
        self.request("Command", "FRC_Initialize", GroupMask=1)

    def reset(self) -> None:
        self.request("Command", "FRC_Reset")

    def abort(self) -> None:
        self.request("Command", "FRC_Abort")

    def get_status(self) -> dict:
        """``FRC_GetStatus``'s reply (module docstring); :class:`RmiError` without a valid
        ``NextSequenceID`` (an integer ≥ 1)."""
        reply = self.request("Command", "FRC_GetStatus")
        seq = reply.get("NextSequenceID")
        if not (isinstance(seq, int) and not isinstance(seq, bool) and seq >= 1):
            raise RmiError(f"RMI: FRC_GetStatus reply without a valid NextSequenceID: {reply}")
        return reply

    def read_joint_angles(self) -> tuple[list[float], int]:
        """``(J1..J6 in degrees as RMI reports them, TimeTag)``."""
        reply = self.request("Command", "FRC_ReadJointAngles", Group=1)
        angles = reply.get("JointAngle")
        try:
            joints = [float(angles[f"J{i}"]) for i in range(1, 7)]
        except (TypeError, KeyError, ValueError):
            raise RmiError(f"RMI: FRC_ReadJointAngles reply without J1..J6: {reply}") from None
        return joints, int(reply.get("TimeTag", 0))

    def call_program(self, program: str, sequence_id: int | None = None) -> int:
        """Send ``FRC_Call`` for ``program`` and return its SequenceID, **without waiting** for
        the reply (it may come only when the program ends). ``sequence_id``: the controller's
        ``NextSequenceID`` (:meth:`get_status`); None: read it now."""
        if sequence_id is None:
            sequence_id = int(self.get_status()["NextSequenceID"])
        self._send({"Instruction": "FRC_Call", "SequenceID": int(sequence_id),
                    "ProgramName": program})
        return int(sequence_id)

    def close(self) -> None:
        """``FRC_Disconnect`` (best effort) and close."""
        if self._sock is None:
            return
        try:
            self._send({"Communication": "FRC_Disconnect"})
        except RmiError:
            pass
        self._sock.close()
        self._sock = None
