"""Helpers for the LSL tests: unique stream names (helpers running the same tests in parallel
on one machine must not see each other's streams) and inlets opened on loopback."""

from __future__ import annotations

import os
import uuid

import pylsl


def unique(name: str) -> str:
    """``name`` made unique to this test process and call."""
    return f"{name}-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def open_inlet(name: str, timeout_s: float = 20.0) -> pylsl.StreamInlet:
    """An inlet on the stream called ``name``, opened (so it buffers from now on)."""
    found = pylsl.resolve_byprop("name", name, 1, timeout_s)
    assert found, f"LSL stream {name!r} not found within {timeout_s} s"
    inlet = pylsl.StreamInlet(found[0], max_buflen=360, recover=False)
    inlet.open_stream(timeout_s)
    return inlet


def pull_all(inlet: pylsl.StreamInlet, expect: int, timeout_s: float = 20.0):
    """Pull until ``expect`` samples arrived (or ``timeout_s``): (samples, time stamps)."""
    import time

    samples, stamps = [], []
    deadline = time.monotonic() + timeout_s
    while len(samples) < expect and time.monotonic() < deadline:
        chunk, ts = inlet.pull_chunk(timeout=0.2)
        samples.extend(chunk)
        stamps.extend(ts)
    return samples, stamps
