"""Fault injection on the wire and in the sensors, from the `[faults]` table or `--fault`.

Keys (dotted, as on the command line: `--fault udp.loss=0.05 --fault can.loss=0.05`):
  udp.loss, udp.delay_s, udp.jitter_s, udp.duplicate, udp.reorder     both directions
  udp.sim_to_controller.<key>, udp.controller_to_sim.<key>              one direction
  can.loss, can.delay_s (and can.sim_to_controller.*, can.controller_to_sim.*)
  sensor.pose_dropout_s = [t0, t1]     no pose sample is sent in [t0, t1) (sim time)
  sensor.joint_dropout_s = [t0, t1]    joint frames carry the held values, JointFresh = 0
  kill.controller_at_s, kill.simulator_at_s   the process kills itself (SIGKILL) then
Each process injects on what it sends; every injected fault is counted (`FaultyOutput`).
Decisions come from a random stream per output seeded by the run's seed, so a lockstep
run with faults repeats too.
"""

from __future__ import annotations

import heapq
import threading
import time
import tomllib
from dataclasses import asdict, dataclass, field

import numpy as np

from quadarm_sim.tomlcheck import ConfigError, Table

STREAMS = ("udp.sim_to_controller", "udp.controller_to_sim",
           "can.sim_to_controller", "can.controller_to_sim")


@dataclass(frozen=True)
class StreamFaults:
    loss: float = 0.0          # probability a message is dropped
    delay_s: float = 0.0       # added latency
    jitter_s: float = 0.0      # + uniform [0, jitter_s)
    duplicate: float = 0.0     # probability a message is sent twice
    reorder: float = 0.0       # probability a message is held back behind the next one

    @property
    def active(self) -> bool:
        return (self.loss > 0 or self.delay_s > 0 or self.jitter_s > 0 or self.duplicate > 0
                or self.reorder > 0)


@dataclass(frozen=True)
class Faults:
    streams: dict = field(default_factory=lambda: {s: StreamFaults() for s in STREAMS})
    pose_dropout_s: tuple[float, float] | None = None
    joint_dropout_s: tuple[float, float] | None = None
    kill_controller_at_s: float | None = None
    kill_simulator_at_s: float | None = None

    def stream(self, name: str) -> StreamFaults:
        return self.streams[name]

    def to_dict(self) -> dict:
        return {"streams": {k: asdict(v) for k, v in self.streams.items() if v.active},
                "pose_dropout_s": self.pose_dropout_s, "joint_dropout_s": self.joint_dropout_s,
                "kill_controller_at_s": self.kill_controller_at_s,
                "kill_simulator_at_s": self.kill_simulator_at_s}


_KEYS = {"udp": ("loss", "delay_s", "jitter_s", "duplicate", "reorder"),
         "can": ("loss", "delay_s")}


def _stream_fields(t: Table, allowed: tuple[str, ...], base: dict) -> dict:
    out = dict(base)
    for key in allowed:
        if t.has(key):
            hi = 1.0 if key in ("loss", "duplicate", "reorder") else 10.0
            out[key] = t.number(key, lo=0.0, hi=hi)
    return out


def faults_from_table(t: Table) -> Faults:
    streams = {}
    for bus in ("udp", "can"):
        bt = t.table(bus)
        both = _stream_fields(bt, _KEYS[bus], {})
        for direction in ("sim_to_controller", "controller_to_sim"):
            dt = bt.table(direction)
            streams[f"{bus}.{direction}"] = StreamFaults(**_stream_fields(dt, _KEYS[bus], both))
            dt.done()
        bt.done()
    s = t.table("sensor")

    def window(key):
        if not s.has(key):
            return None
        a, b = s.vector(key, 2, lo=0.0, hi=1e5)
        if b <= a:
            raise ConfigError(f"{s.path}.{key}: [t0, t1] needs t1 > t0, got [{a}, {b}]")
        return (a, b)
    pose, joint = window("pose_dropout_s"), window("joint_dropout_s")
    s.done()
    k = t.table("kill")
    kill_c = k.number("controller_at_s", lo=0.0, hi=1e5) if k.has("controller_at_s") else None
    kill_s = k.number("simulator_at_s", lo=0.0, hi=1e5) if k.has("simulator_at_s") else None
    k.done()
    t.done()
    return Faults(streams, pose, joint, kill_c, kill_s)


def parse_fault_options(options: list[str]) -> dict:
    """`--fault a.b=V` options -> a nested dict for the [faults] table (V read as TOML)."""
    out: dict = {}
    for opt in options or []:
        key, sep, value = opt.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--fault {opt!r}: expected KEY=VALUE, e.g. udp.loss=0.05")
        try:
            parsed = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            raise ConfigError(f"--fault {opt!r}: {value!r} is not a number, list or string") from None
        node = out
        parts = key.strip().split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--fault {opt!r}: {p} is not a table")
        node[parts[-1]] = parsed
    return out


def merge_tables(base: dict, extra: dict) -> dict:
    out = dict(base)
    for k, v in extra.items():
        out[k] = merge_tables(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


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
