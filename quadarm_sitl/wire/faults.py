"""Fault injection on what a process sends: one `FaultyOutput` per stream (the faults
themselves are configuration: `quadarm_sitl.config.faults`)."""

from __future__ import annotations

import heapq
import threading
import time

import numpy as np

from quadarm_sitl.config.faults import STREAMS, StreamFaults


class DelayLine:
    """A thread that sends what is due, in due-time order: one per faulty output, started
    on the first message it is given, stopped by `close()`."""

    def __init__(self):
        self._heap: list = []
        self._cv = threading.Condition()
        self._n = 0
        self._thread = None
        self._closed = False

    def schedule(self, due: float, send, payload) -> None:
        with self._cv:
            if self._closed:
                return
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, daemon=True,
                                                name="fault-delay-line")
                self._thread.start()
            self._n += 1
            heapq.heappush(self._heap, (due, self._n, send, payload))
            self._cv.notify()

    def pending(self) -> int:
        with self._cv:
            return len(self._heap)

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._closed and (not self._heap
                                            or self._heap[0][0] > time.monotonic()):
                    self._cv.wait(None if not self._heap else self._heap[0][0] - time.monotonic())
                if self._closed:
                    return
                _due, _n, send, payload = heapq.heappop(self._heap)
            try:
                send(payload)
            except Exception:       # noqa: BLE001 - the link closed at the end of the run
                pass

    def close(self) -> None:
        """Stop the thread; what is still waiting is never sent (counted `pending`)."""
        with self._cv:
            self._closed = True
            self._cv.notify()
        if self._thread is not None:
            self._thread.join(timeout=1.0)


class FaultyOutput:
    """`send(payload)` through the configured faults of one stream, counting each.

    Every decision is drawn when a message is offered, in the caller's thread (the log's
    fault events come from there too); the delay line only sends. The counts add up to
    what went on the wire: offered - dropped + duplicated = sent + pending, where `sent`
    counts what reached the link and `pending` what a delay still held at the report.
    """

    REORDER_HOLD_S = 0.02      # a held-back message goes out by then at the latest

    def __init__(self, faults: StreamFaults, send, seed: int, stream: str, on_fault=None):
        self.faults, self._send, self.stream = faults, send, stream
        self.active = faults.active            # read once: it is asked at every message
        self.rng = np.random.default_rng([seed, STREAMS.index(stream)])
        self._counts = {"offered": 0, "dropped": 0, "duplicated": 0, "delayed": 0,
                        "reordered": 0, "sent": 0}
        self.on_fault = on_fault
        self._held = None                      # (payload, delays of its copies)
        self._lock = threading.Lock()
        self._line = DelayLine()

    @property
    def counts(self) -> dict:
        with self._lock:
            return dict(self._counts, pending=self._line.pending()
                        + (len(self._held[1]) if self._held else 0))

    def reset_counts(self) -> None:
        """Start the accounts afresh (at tick 0: the discovery before it is not counted)."""
        with self._lock:
            self._counts = dict.fromkeys(self._counts, 0)

    def _note(self, kind: str) -> None:
        with self._lock:
            self._counts[kind] += 1
        if self.on_fault:
            self.on_fault(self.stream, kind)

    def _transmit(self, payload) -> None:
        with self._lock:
            self._counts["sent"] += 1
        self._send(payload)

    def _delay(self) -> float:
        """The delay of one copy (drawn now; noted when there is one)."""
        f = self.faults
        delay = f.delay_s + (f.jitter_s * self.rng.random() if f.jitter_s > 0 else 0.0)
        if delay > 0:
            self._note("delayed")
        return delay

    def _emit(self, payload, delay: float) -> None:
        if delay > 0:
            self._line.schedule(time.monotonic() + delay, self._transmit, payload)
        else:
            self._transmit(payload)

    def __call__(self, payload) -> None:
        f = self.faults
        with self._lock:
            self._counts["offered"] += 1
        if not self.active:
            self._transmit(payload)
            return
        if f.loss > 0 and self.rng.random() < f.loss:
            self._note("dropped")
            return
        copies = 2 if f.duplicate > 0 and self.rng.random() < f.duplicate else 1
        if copies == 2:
            self._note("duplicated")
        delays = [self._delay() for _ in range(copies)]
        if f.reorder > 0 and self._held is None and self.rng.random() < f.reorder:
            self._note("reordered")
            held = (payload, delays)
            with self._lock:
                self._held = held
            self._line.schedule(time.monotonic() + self.REORDER_HOLD_S, self._release, held)
            return
        for delay in delays:
            self._emit(payload, delay)
        if self._held is not None:
            self._release(self._held)

    def _release(self, held) -> None:
        """Send a held-back message (and its duplicate): after the next message, or by
        REORDER_HOLD_S, whichever comes first."""
        with self._lock:
            if self._held is not held:
                return
            self._held = None
        payload, delays = held
        for delay in delays:
            self._emit(payload, delay)

    def close(self) -> None:
        self._line.close()
