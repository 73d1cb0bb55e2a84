"""The tick loop's links to a controller over the wire (firmware_iface/SPEC.md): when the
simulator sends a tick's data, how long it waits, and which answer counts.

- `LockstepLink`: sim time advances only when the answer to tick k is in, however long it
  takes; time-outs bring re-sends. The controller is lost only when its process has ended
  (`ControllerWatch`, when the run started it) or no complete answer has come for
  `lockstep_lost_after_s` of wall time; the run then ends through the failsafe, with the
  reason. So no tick is ever flown without its answer while the controller lives: a
  lockstep flight is the same under any load.
- `RealtimeLink`: ticks are paced by the wall clock; the answer to tick k is given until
  `realtime_reply_window` of the tick, a later one is used from the next tick on.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from quadarm_iface.types import Commands

from quadarm_sitl.flight.loop import NO_ANSWER, Answer
from quadarm_sitl.wire.pacing import deadline_misses
from quadarm_sitl.wire.simulator import Simulator
from quadarm_sitl.wire.stats import percentiles, rate_hz
from quadarm_sitl.wire.waits import wait_readable, wait_readable_spin_first

TELEMETRY_GRACE_S = 0.001     # real time: how long the telemetry may trail the commands


@dataclass
class ExchangeStats:
    ticks: int = 0
    stalls: int = 0              # ticks that needed at least one re-send
    resends: int = 0
    longest_stall: dict | None = None   # the tick re-sent most: {"tick", "resends"}
    latency_s: list = field(default_factory=list)   # tick data sent -> its answer in

    def resent(self, k: int, times: int) -> None:
        """Tick k's data went out again, the `times`-th time."""
        self.resends += 1
        self.stalls += times == 1
        if self.longest_stall is None or times > self.longest_stall["resends"]:
            self.longest_stall = {"tick": k, "resends": times}


class _WireLink:
    """What both wire links share: sending a tick, the end, the log, the report."""
    mode = ""

    def __init__(self, sim: Simulator):
        self.sim, self.wire = sim, sim.wire
        self.stats = ExchangeStats()
        self._sent = ([], [])          # this tick's datagrams and frames (for re-sends)
        self.sent_at = 0.0             # perf_counter when this tick's data went out
        self._failure_given = False    # the controller's failure handed to the loop
        self._health_from = None       # (latencies, arrivals, wall time) at the last health()
        self.wire_cpu_s = 0.0          # this process's CPU time in the wire's work (below)
        for name in ("begin_tick", "send", "answer", "log_traffic"):
            setattr(self, name, self._clocked(getattr(self, name)))

    def _clocked(self, method):
        """`method` with its CPU time added to `wire_cpu_s`: what the simulator does for
        the wire (pacing, sending, waiting and reading, logging the traffic), apart from
        the flight the in-process loop flies too."""
        def clocked(*args):
            t0 = time.process_time()
            try:
                return method(*args)
            finally:
                self.wire_cpu_s += time.process_time() - t0
        return clocked

    def start(self) -> None:
        self.sim.pin_cpu("simulator")
        self.sim.await_controller()

    def begin_tick(self, k: int, t: float) -> None:
        self.sim.begin_tick(k)

    def send(self, k, truth, meas, pose_new, pose_count, joint_new) -> None:
        self._sent = self.sim.tick_messages(k, truth, meas, pose_new, pose_count, joint_new)
        self.sim.transmit(*self._sent)
        self.sent_at = time.perf_counter()
        self.sim.flush_gcs()           # the tick's messages once: re-sends are not copied
        self.stats.ticks += 1

    def failed(self) -> Answer | None:
        """The controller's failure as an answer, once, when it has told us of one."""
        failure = self.sim.controller_failure
        if failure is None or self._failure_given:
            return None
        self._failure_given = True
        return Answer(failure=failure)

    def end(self, end_tick, truth, meas) -> None:
        self.sim.end_of_run(end_tick, truth, meas)

    def log_traffic(self, recorder) -> None:
        self.sim.log_traffic(recorder)

    def health(self) -> dict:
        """The wire since the last call (the flight log's /flight/status, once a second):
        the answers' latency, the controller's streams' arrival rates (wall clock), and
        the stalls and re-sends so far."""
        s, arrivals = self.stats, self.sim.arrivals
        now = time.perf_counter()
        start = self._health_from or (0, {name: 0 for name in arrivals}, None)
        latency = np.asarray(s.latency_s[start[0]:]) * 1e3
        elapsed = None if start[2] is None else now - start[2]
        self._health_from = (len(s.latency_s), {n: len(v) for n, v in arrivals.items()}, now)
        return {"ticks": s.ticks, "stalls": s.stalls, "resends": s.resends,
                "reply_latency_ms_p50": float(np.median(latency)) if latency.size else None,
                "reply_latency_ms_max": float(latency.max()) if latency.size else None,
                **{f"{name}_hz": (len(times) - start[1].get(name, 0)) / elapsed
                   if elapsed else None for name, times in arrivals.items()}}

    def report(self, failsafe, sensor_faults) -> dict:
        """The simulator's accounts (merged with the controller's into streams by the run)."""
        s = self.stats
        return {"simulator": self.sim.accounts() | {
                    "wire_cpu_s": self.wire_cpu_s,
                    "sensor_faults": dict(sensor_faults.counts),
                    # what the simulator checked of the answers, and the vehicle's limits
                    "input_checks": dict(self.sim.input_checks,
                                         saturated_commands=failsafe.saturated_commands)},
                "max_command_age_s": failsafe.max_command_age_s,
                "lockstep": {"ticks": s.ticks, "stalls": s.stalls, "resends": s.resends,
                             "longest_stall": s.longest_stall, "missed": failsafe.missed,
                             "failsafe_ticks": failsafe.failsafe_ticks,
                             "reply_latency_ms": percentiles(np.asarray(s.latency_s) * 1e3)}}


class LockstepLink(_WireLink):
    mode = "lockstep"
    log_while_waiting = True       # the log of the last tick is written while the controller works

    def __init__(self, sim: Simulator, controller_watch=None):
        """`controller_watch`: the controller's process
        (quadarm_sitl.wire.reports.ControllerWatch) when known."""
        super().__init__(sim)
        self.controller_watch = controller_watch
        self.lost: str | None = None   # why the controller was given up, once it is
        self._answered_at = 0.0        # perf_counter of the last complete answer (or start)

    def start(self) -> None:
        super().start()
        self._answered_at = time.perf_counter()

    def now(self, t: float) -> float:
        return t                   # staleness on sim time

    def _lost(self, now: float) -> str | None:
        """Why the controller is lost (SPEC.md, lockstep step 4), or None while it is not."""
        watch = self.controller_watch
        if watch is not None and not watch.alive():
            return f"its process (pid {watch.pid}) has ended"
        if now - self._answered_at > self.wire.lockstep_lost_after_s:
            return (f"no answer from it for {now - self._answered_at:.1f} s of wall time "
                    f"(lockstep_lost_after_s = {self.wire.lockstep_lost_after_s:g} s)")
        return None

    def answer(self, k: int) -> Answer:
        """The answer to tick k, waited for while the controller is not lost (judged at
        each re-send, and at once when its process ends), re-sending the tick's data every
        `lockstep_timeout_s`. Each wait polls for `lockstep_spin_s` (the controller's
        step), then sleeps until an arrival, the next re-send or the controller's end."""
        w, sim = self.wire, self.sim
        deadline = self.sent_at + w.lockstep_timeout_s
        resends = 0
        watch = self.controller_watch
        fds = [sim.udp, sim.bus] + ([watch] if watch is not None and watch.selectable else [])
        while True:
            sim.receive()
            if (failed := self.failed()) is not None:
                self.lost = failed.failure.reason      # no answer is waited for again
                return failed
            if sim.answers.complete(k):    # controls, torques, and the telemetry if expected
                self._answered_at = time.perf_counter()
                self.stats.latency_s.append(self._answered_at - self.sent_at)
                return Answer(k, *sim.answers.take(k))
            if self.lost is not None:
                return NO_ANSWER
            now = time.perf_counter()
            if now >= deadline:
                self.lost = self._lost(now)
                if self.lost is not None:
                    return Answer(lost=self.lost)
                resends += 1
                self.stats.resent(k, resends)
                sim.resend(k, self._sent)
                deadline = now + w.lockstep_timeout_s
            ready = wait_readable_spin_first(fds, deadline,
                                             w.lockstep_spin_s if not resends else 0.0)
            if watch in ready:             # its process has ended: judged at once
                deadline = now


class RealtimeLink(_WireLink):
    mode = "realtime"
    log_while_waiting = False      # the log after the answer: it must not delay it

    def __init__(self, sim: Simulator):
        super().__init__(sim)
        self.wall0 = None
        self.tick_starts = []
        self._sent_wall = {}       # tick -> wall time its data went out

    def start(self) -> None:
        super().start()
        self.wall0 = time.perf_counter()

    def now(self, t: float) -> float:
        return time.perf_counter()    # staleness on wall time

    def begin_tick(self, k: int, t: float) -> None:
        super().begin_tick(k, t)
        deadline = self.wall0 + t
        self._serve_until(deadline, deadline - self.wire.realtime_spin_s)   # pace
        self.tick_starts.append(time.perf_counter())

    def send(self, k, truth, meas, pose_new, pose_count, joint_new) -> None:
        super().send(k, truth, meas, pose_new, pose_count, joint_new)
        self._sent_wall[k] = self.sent_at

    def _serve_until(self, until: float, poll_from: float, done=lambda: False) -> None:
        """Read arrivals until `done()` or the clock (perf_counter) reaches `until`,
        asleep in select() before `poll_from` and polling after it."""
        sim = self.sim
        while not done() and time.perf_counter() < until:
            wait_readable([sim.udp, sim.bus], until, poll_from)
            sim.receive()

    def _poll_from_now(self, until: float) -> float:
        return time.perf_counter() if self.wire.realtime_spin_s > 0 else until

    def answer(self, k: int) -> Answer:
        """Give the answer to tick k until the reply window closes, then take the newest
        complete answer (any tick; older ones discarded) and its telemetry, which may
        trail the commands by TELEMETRY_GRACE_S."""
        sim = self.sim
        until = self.wall0 + k * sim.dt + self.wire.realtime_reply_window * sim.dt
        self._serve_until(until, self._poll_from_now(until),
                          lambda: sim.answers.has_commands(k))
        answered, reply = self._newest_reply()
        if (failed := self.failed()) is not None:
            return failed
        if reply is None:
            return NO_ANSWER
        if self.wire.telemetry:
            until = time.perf_counter() + TELEMETRY_GRACE_S
            self._serve_until(until, self._poll_from_now(until),
                              lambda: sim.answers.has_internals(answered))
        return Answer(answered, reply, sim.answers.take_internals(answered))

    def _newest_reply(self) -> tuple[int | None, Commands | None]:
        self.sim.receive()
        newest = self.sim.answers.newest()
        if newest is None:
            return None, None
        k, reply = newest
        sent = self._sent_wall.pop(k, None)
        if sent is not None:
            self.stats.latency_s.append(time.perf_counter() - sent)
        for old in [t for t in self._sent_wall if t < k]:
            del self._sent_wall[old]
        return k, reply

    def report(self, failsafe, sensor_faults) -> dict:
        return super().report(failsafe, sensor_faults) | {"realtime": self._realtime_report()}

    def _realtime_report(self) -> dict:
        dt = self.sim.dt
        starts = np.asarray(self.tick_starts)
        periods = np.diff(starts) * 1e3
        misses, miss_pct = deadline_misses(starts, starts[0] if len(starts) else 0.0, dt)
        return {
            "tick_period_ms": percentiles(periods),
            "deadline_misses": misses,
            "deadline_miss_pct": miss_pct,
            "rates_hz": {name: rate_hz(times) for name, times in self.sim.arrivals.items()},
        }
