"""Robust decoding, complete reception and per-channel accounting of LCM messages.

- :class:`UdpmReceiver` reads every LCM packet of a ``udpm://`` URL from a socket of its own, in a
  thread, in arrival order, and queues the messages of the channels it is asked for. (A
  subscription through ``DrakeLcm`` queues at most *one* message between two polls and drops
  the later ones: the oldest unread message is kept. A controller polling twice a period then
  loses status messages whenever two arrive between polls, and a reordered pair looks like a
  lost message.) :class:`SubscriptionQueue` is the fallback for other URLs (``memq://`` in
  tests), with ``DrakeLcm``'s one-message queue.
- :class:`LcmReceiver` is the diagram's side: every controller period it takes what arrived on
  each channel since the previous period and outputs it as a :class:`MessageBatch` (raw
  messages with their arrival times, in arrival order), so the watchdog can look at *every*
  message.
- :class:`SequenceTracker` classifies the stamps of a stream's messages in arrival order
  (in order, missing before, out of order, replayed) and counts them.
- :class:`TolerantSerializer` is the ``SerializerInterface`` given to Drake's
  ``LcmSubscriberSystem`` (the driver side): a message that does not decode as the channel's
  type (garbage, another type on the same channel) is counted and ignored instead of raising
  inside the simulator, so a bad packet cannot crash a process.
- :class:`StreamMonitor` subscribes to a channel through ``DrakeLcm`` and counts the messages it
  sees (the driver's command stream): a sender stamps each message with a strictly increasing
  time (``utime`` / ``timestamp``, µs) in steps of its period, so a step of ``k`` periods means
  ``k − 1`` messages were lost on the wire.

The counters are diagnostics (logged by the watchdog, reported by the driver); control decisions
use only what is in the context.
"""

from __future__ import annotations

import collections
import re
import socket
import struct
import threading
import time
from dataclasses import dataclass

from pydrake.common.value import AbstractValue, Value
from pydrake.lcm import DrakeLcmInterface
from pydrake.systems.framework import Context, LeafSystem, State
from pydrake.systems.lcm import PySerializer

_SHARED_TYPES: dict[type, type] = {}


def shared_message_type(lcm_type: type) -> type:
    """A subclass of ``lcm_type`` whose copies are the object itself.

    Drake copies abstract values often (every copy of a context's state deep-copies a Python
    object); decoded messages are never modified, so sharing them is safe and saves most of the
    per-tick cost of Python message types.
    """
    if lcm_type not in _SHARED_TYPES:
        _SHARED_TYPES[lcm_type] = type(
            f"Shared_{lcm_type.__name__}", (lcm_type,),
            {"__slots__": (), "__copy__": lambda self: self,
             "__deepcopy__": lambda self, memo: self},
        )
    return _SHARED_TYPES[lcm_type]


class TolerantSerializer(PySerializer):
    """``PySerializer`` for ``lcm_type`` that ignores (and counts) undecodable messages; the
    decoded messages are :func:`shared_message_type` instances (read-only by convention)."""

    def __init__(self, lcm_type):
        super().__init__(lcm_type)
        self._shared = shared_message_type(lcm_type)
        self.undecodable = 0

    def CreateDefaultValue(self) -> AbstractValue:
        message = self._lcm_type()
        message.__class__ = self._shared
        return AbstractValue.Make(message)

    def Deserialize(self, buffer, abstract_value: AbstractValue) -> None:
        try:
            message = self._lcm_type.decode(buffer)
        except Exception:  # decode raises ValueError/struct.error/...: keep the last message
            self.undecodable += 1
            return
        message.__class__ = self._shared
        abstract_value.set_value(message)


@dataclass
class StreamStats:
    """Counters of one channel (messages)."""

    received: int = 0
    undecodable: int = 0
    missing: int = 0
    #: messages whose stamp is not newer than the newest before them (``late`` + ``replayed``)
    out_of_order: int = 0
    #: out-of-order messages with a stamp not seen before (reordered or delayed on the wire)
    late: int = 0
    #: out-of-order messages with a stamp already received (a duplicate or a replay), or older
    #: than the tracker's window
    replayed: int = 0
    first_stamp_us: int | None = None
    last_stamp_us: int | None = None
    first_arrival_s: float | None = None
    last_arrival_s: float | None = None


class StreamMonitor:
    """Counts every message on ``channel`` (see the module docstring).

    ``stamp`` names the message field with the sender's time in µs; ``period_s`` is the sender's
    nominal period (a step above 1.5 periods counts ``round(step / period) − 1`` missing
    messages; a step ≤ 0, e.g. a restarted sender, counts as out of order). Arrival times are
    ``time.perf_counter()`` when the message was handled. Only the type fingerprint and the
    stamp are read (the stamp must be the type's first field, as in Drake's types).
    """

    def __init__(self, lcm: DrakeLcmInterface, channel: str, lcm_type, stamp: str,
                 period_s: float):
        if lcm_type.__slots__[0] != stamp:
            raise ValueError(f"{lcm_type.__name__}: the stamp {stamp!r} must be the first field")
        self._fingerprint = lcm_type._get_packed_fingerprint()
        self._period_us = period_s * 1e6
        self.stats = StreamStats()
        lcm.Subscribe(channel, self._handle)

    def _handle(self, data: bytes) -> None:
        s = self.stats
        now = time.perf_counter()
        # Only the stamp is needed: the 8-byte type fingerprint, then the stamp (int64, big
        # endian) as the first field.
        if len(data) < 16 or data[:8] != self._fingerprint:
            s.undecodable += 1
            return
        s.received += 1
        stamp = struct.unpack_from(">q", data, 8)[0]
        if s.last_stamp_us is not None:
            step = stamp - s.last_stamp_us
            if step <= 0:
                s.out_of_order += 1
            elif step > 1.5 * self._period_us:
                s.missing += round(step / self._period_us) - 1
        if s.first_stamp_us is None:
            s.first_stamp_us, s.first_arrival_s = stamp, now
        s.last_stamp_us, s.last_arrival_s = stamp, now


# ---- complete reception -----------------------------------------------------------------------

#: LCM UDPM packet magics: a whole message ("LC02") and a fragment of a large one ("LC03").
LCM_SHORT_MAGIC = 0x4C433032
LCM_FRAGMENT_MAGIC = 0x4C433033
_UDPM_RE = re.compile(r"^udpm://(?P<group>[0-9.]+):(?P<port>[0-9]+)(\?.*)?$")


def parse_udpm_url(url: str) -> tuple[str, int]:
    """``(group, port)`` of a ``udpm://GROUP:PORT?...`` LCM URL."""
    match = _UDPM_RE.match(url)
    if match is None:
        raise ValueError(f"{url!r}: not a 'udpm://GROUP:PORT' LCM URL")
    return match.group("group"), int(match.group("port"))


def open_udpm_socket(url: str, receive_buffer_bytes: int = 1 << 22) -> socket.socket:
    """A UDP socket receiving the multicast group of ``url`` as LCM's own receiver does
    (``SO_REUSEADDR``, bound to the port on every interface, group joined on the default one),
    so it shares the port with the other LCM clients of this machine. The kernel buffers what
    arrives while the socket is not read (up to ``receive_buffer_bytes``, capped by
    ``net.core.rmem_max``)."""
    group, port = parse_udpm_url(url)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer_bytes)
    except OSError:
        pass
    sock.bind(("", port))
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                    struct.pack("4s4s", socket.inet_aton(group), socket.inet_aton("0.0.0.0")))
    return sock


def parse_lcm_packet(data: bytes) -> tuple[bytes, bytes] | None:
    """``(channel, payload)`` of an LCM UDPM packet holding a whole message; the first fragment
    of a fragmented message gives ``(channel, b"")`` (such large messages are not expected here:
    the caller counts it as undecodable); ``None`` for anything else (later fragments, other
    traffic)."""
    if len(data) < 9:
        return None
    magic = struct.unpack_from(">I", data, 0)[0]
    if magic == LCM_SHORT_MAGIC:
        end = data.find(b"\0", 8)
        if end < 0:
            return None
        return data[8:end], data[end + 1:]
    if magic == LCM_FRAGMENT_MAGIC and len(data) > 20:
        if struct.unpack_from(">H", data, 16)[0] != 0:   # fragment_no
            return None
        end = data.find(b"\0", 20)
        return (data[20:end], b"") if end >= 0 else None
    return None


class UdpmReceiver:
    """Every message of ``channels`` on a ``udpm://`` URL, in arrival order (module docstring).

    The socket is opened at construction (from then on the kernel keeps what arrives); the
    thread reading it starts with :meth:`start` (or the first :meth:`wait_for` / :meth:`drain`),
    and inherits the scheduling policy of the thread that starts it (``SCHED_FIFO`` inside
    :func:`~cowlift_drake.link.realtime.realtime_loop`). It only appends
    ``(time.perf_counter(), payload)`` to the channel's queue, so the GIL is held for a few
    microseconds per packet. :meth:`close` ends it.
    """

    def __init__(self, url: str, channels: list[str]):
        self.url = url
        self._sock = open_udpm_socket(url)
        self._sock.settimeout(0.1)
        self._queues: dict[bytes, collections.deque] = {
            c.encode(): collections.deque() for c in channels}
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.error: BaseException | None = None

    def start(self) -> None:
        if self._thread is None and not self._stop.is_set():
            self._thread = threading.Thread(target=self._run, name="cowlift-lcm-receive",
                                            daemon=True)
            self._thread.start()

    def _run(self) -> None:
        queues, recv, now = self._queues, self._sock.recv, time.perf_counter
        try:
            while not self._stop.is_set():
                try:
                    data = recv(65536)
                except TimeoutError:
                    continue
                t = now()
                parsed = parse_lcm_packet(data)
                if parsed is not None:
                    queue = queues.get(parsed[0])
                    if queue is not None:
                        queue.append((t, parsed[1]))
        except BaseException as exc:   # reported by drain(); the watchdog then sees no data
            self.error = exc

    def poll(self) -> None:
        self.start()

    def pending(self, channel: str) -> int:
        return len(self._queues[channel.encode()])

    def drain(self, channel: str) -> tuple:
        """What arrived on ``channel`` since the last drain: ``((arrival_s, payload), ...)``."""
        self.start()
        if self.error is not None:
            raise RuntimeError(f"the LCM receive thread failed: {self.error}")
        queue = self._queues[channel.encode()]
        return tuple(queue.popleft() for _ in range(len(queue)))

    def wait_for(self, channels: list[str], timeout_s: float) -> bool:
        """Block until every one of ``channels`` has a queued message, or ``timeout_s``."""
        self.start()
        deadline = time.monotonic() + timeout_s
        while not all(self.pending(c) for c in channels):
            if time.monotonic() > deadline:
                return False
            time.sleep(0.002)
        return True

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._sock.close()


class SubscriptionQueue:
    """The same interface as :class:`UdpmReceiver` through ``DrakeLcm`` subscriptions (any URL,
    e.g. ``memq://``); :meth:`poll` handles the subscriptions. LCM keeps at most one unread
    message per subscription, so messages arriving between two polls but the first are lost."""

    def __init__(self, lcm: DrakeLcmInterface, channels: list[str]):
        self._lcm = lcm
        self._queues = {c: collections.deque() for c in channels}
        for channel, queue in self._queues.items():
            lcm.Subscribe(channel, lambda data, q=queue: q.append((time.perf_counter(), data)))

    def start(self) -> None:
        pass

    def poll(self) -> None:
        self._lcm.HandleSubscriptions(0)

    def pending(self, channel: str) -> int:
        return len(self._queues[channel])

    def drain(self, channel: str) -> tuple:
        queue = self._queues[channel]
        return tuple(queue.popleft() for _ in range(len(queue)))

    def wait_for(self, channels: list[str], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while True:
            self._lcm.HandleSubscriptions(5)
            if all(self.pending(c) for c in channels):
                return True
            if time.monotonic() > deadline:
                return False

    def close(self) -> None:
        pass


def message_queues(lcm: DrakeLcmInterface, channels: list[str]):
    """A :class:`UdpmReceiver` for a ``udpm://`` ``lcm``, else a :class:`SubscriptionQueue`."""
    url = lcm.get_lcm_url()
    if url.startswith("udpm://"):
        return UdpmReceiver(url, channels)
    return SubscriptionQueue(lcm, channels)


class MessageBatch:
    """The raw messages that arrived on one channel during one controller period, in arrival
    order: ``messages`` = ``((arrival_s, payload), ...)`` (``time.perf_counter`` s, bytes);
    ``seq`` numbers the batches (a reader processes each batch once). Immutable: copies are the
    object itself (Drake copies abstract state often)."""

    __slots__ = ("messages", "seq")

    def __init__(self, seq: int = 0, messages: tuple = ()):
        self.seq = seq
        self.messages = messages

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self


class LcmReceiver(LeafSystem):
    """Every ``period_s`` (offset 0), the messages that arrived on each channel since the
    previous period, as a :class:`MessageBatch` per channel.

    A periodic unrestricted update drains ``queues`` (:func:`message_queues`) into the state;
    at the same instant the simulator handles unrestricted updates before discrete ones, so a
    reader's periodic discrete update at that instant sees the new batch.

    .. pydrake_system::

        name: LcmReceiver
        input_ports: []
        output_ports:
        - <output_name>

    Ports: one abstract output (:class:`MessageBatch`) per entry of ``outputs``
    (``{output_name: channel}``).
    """

    def __init__(self, queues, outputs: dict[str, str], period_s: float):
        super().__init__()
        self.queues = queues
        self._channels = list(outputs.values())
        self._seq = 0
        self._indices = []
        for name in outputs:
            index = self.DeclareAbstractState(Value(MessageBatch()))
            self._indices.append(index)
            self.DeclareStateOutputPort(name, index)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_s, 0.0, self._update)

    def _update(self, context: Context, state: State) -> None:
        self.queues.poll()
        seq = int(context.get_abstract_state(self._indices[0]).get_value().seq) + 1
        for index, channel in zip(self._indices, self._channels, strict=True):
            state.get_mutable_abstract_state(index).set_value(
                MessageBatch(seq, self.queues.drain(channel)))


class SequenceTracker:
    """Classifies the stamps (µs) of one stream's messages in arrival order and counts them in
    :attr:`stats` (a :class:`StreamStats`).

    Against the newest stamp N received before it, a message with stamp u is

    - ``"first"`` (the first message), or ``"in_order"`` (u > N); a step u − N above 1.5
      periods counts ``round((u − N) / period) − 1`` missing messages;
    - ``"out_of_order"`` (u ≤ N, u never received: reordered or delayed on the wire): it did
      arrive, so it is taken back from the missing count;
    - ``"replayed"`` (u ≤ N and already received, or older than the last ``window`` stamps).

    Only the last ``window`` stamps are remembered (bounded cost per message).
    """

    def __init__(self, period_s: float, window: int = 1024):
        self.period_us = period_s * 1e6
        self.stats = StreamStats()
        self._window = window
        self._seen: set[int] = set()
        self._order: collections.deque = collections.deque()

    def reset(self, stamp_us: int | None = None, arrival_s: float | None = None) -> None:
        """Start counting afresh (optionally from a first message already received)."""
        self.stats = StreamStats()
        self._seen.clear()
        self._order.clear()
        if stamp_us is not None:
            self.classify(stamp_us, arrival_s)

    def _remember(self, stamp: int) -> None:
        self._seen.add(stamp)
        self._order.append(stamp)
        if len(self._order) > self._window:
            self._seen.discard(self._order.popleft())

    def classify(self, stamp: int, arrival_s: float | None = None) -> str:
        s = self.stats
        s.received += 1
        newest = s.last_stamp_us
        if newest is None:
            s.first_stamp_us = s.last_stamp_us = stamp
            s.first_arrival_s = s.last_arrival_s = arrival_s
            self._remember(stamp)
            return "first"
        if stamp > newest:
            step = stamp - newest
            if step > 1.5 * self.period_us:
                s.missing += round(step / self.period_us) - 1
            s.last_stamp_us, s.last_arrival_s = stamp, arrival_s
            self._remember(stamp)
            return "in_order"
        s.out_of_order += 1
        if stamp in self._seen or not self._order or stamp < self._order[0]:
            s.replayed += 1
            return "replayed"
        s.late += 1
        if s.missing > 0:
            s.missing -= 1
        self._remember(stamp)
        return "out_of_order"
