"""What an in-process tick costs, part by part, in a unit that travels between machines.

The unit is one call of Pinocchio's forward dynamics (`aba`) on the run's own plant model,
timed in the same process around the flight: the physics of one RK4 stage. A tick that costs
60 ABA units costs 60 times what the physics of one stage costs, whatever the machine.

`tick_parts` flies a real in-process flight (the same `TickLoop` and `InProcessLink` as
`quadarm-sitl run --transport inproc`) with each part of the tick wrapped in a clock that
counts exclusive time (a part's clock stops while a part it calls runs: the controller's
call of the reference counts as the reference, which the controller and the loop are
handed clocked, as a ClockedReference):
  truth (the plant's ground truth), sensors (sampling and injected sensor faults),
  reference (the desired EE trajectory), controller (its step and its internals),
  failsafe (which commands fly), metrics, plant (the integration over the tick), log
  (the flight recorder, when `log` is set), and loop (the rest: the loop itself and the
  clocks' own cost), so the parts add up to the measured tick.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

PARTS = ("truth", "sensors", "reference", "controller", "failsafe", "metrics", "plant",
         "log", "loop")


def aba_unit_args(cfg) -> tuple:
    """The unit's call's arguments, (model, data, q, v, tau) for `pin.aba`: the run's plant
    model at its initial state, hovering (the weight held by a vertical force on the
    base)."""
    from quadarm_sitl.flight.inputs import flight_start

    plant = flight_start(cfg).plant
    model, data = plant.model, plant.model.createData()
    q, v = plant.q.copy(), np.zeros(model.nv)
    tau = np.zeros(model.nv)
    tau[2] = cfg.vehicle.total_mass_kg * cfg.vehicle.gravity_m_s2
    return model, data, q, v, tau


def aba_cost_us(cfg, calls: int = 2000, repeats: int = 7, clock=time.perf_counter) -> float:
    """Median over `repeats` blocks of the mean time of one unit call (`aba_unit_args`,
    us); `clock`: wall (perf_counter) or this process's CPU time (process_time)."""
    model, data, q, v, tau = aba_unit_args(cfg)
    blocks = []
    for _ in range(repeats):
        t0 = clock()
        for _ in range(calls):
            pin.aba(model, data, q, v, tau)
        blocks.append((clock() - t0) / calls * 1e6)
    return statistics.median(blocks)


class PartClocks:
    """Exclusive time per named part of the calls it wraps."""

    def __init__(self):
        self.seconds = dict.fromkeys(PARTS, 0.0)
        self._inner: list[float] = []      # per open call: the time of the calls it made

    def wrap(self, part: str, fn):
        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            self._inner.append(0.0)
            try:
                return fn(*args, **kwargs)
            finally:
                spent = time.perf_counter() - t0
                self.seconds[part] += spent - self._inner.pop()
                if self._inner:
                    self._inner[-1] += spent
        return timed


class ClockedReference:
    """The run's reference (the controller contract's `Reference`, and the loop's), each
    evaluation clocked as the part "reference": handed to the controller and to the loop
    in place of the reference itself."""

    def __init__(self, reference, clocks: PartClocks):
        self._pose_and_rate = clocks.wrap("reference", reference)
        self.acceleration = clocks.wrap("reference", reference.acceleration)
        self.jerk_and_snap = clocks.wrap("reference", reference.jerk_and_snap)

    def __call__(self, t_s: float):
        return self._pose_and_rate(t_s)


def tick_parts(cfg, controller_spec: str | None = None, log: bool = False) -> dict:
    """Fly cfg in process with every part clocked. Returns {"ticks", "tick_us" (the wall
    time of the loop a tick), "parts_us" (part -> us a tick; they add up to tick_us)}."""
    from quadarm_sitl.flight.controllers import build_controller
    from quadarm_sitl.flight.inputs import flight_start
    from quadarm_sitl.flight.loop import InProcessLink, TickLoop
    from quadarm_sitl.flightlog.recorder import FlightRecorder

    clocks = PartClocks()
    built = flight_start(cfg)
    start = built._replace(reference=ClockedReference(built.reference, clocks))
    controller = build_controller(cfg, controller_spec, start.reference)
    with tempfile.TemporaryDirectory() as tmp:
        recorder = FlightRecorder(Path(tmp) / "tick.mcap", {}, cfg.seed, "inproc") if log \
            else None
        link = InProcessLink(controller)
        loop = TickLoop(cfg, link, recorder, start=start)
        plant, sensors = loop.plant, loop.sensors
        plant.truth = clocks.wrap("truth", plant.truth)
        plant.step = clocks.wrap("plant", plant.step)
        sensors.sample = clocks.wrap("sensors", sensors.sample)
        loop.sensor_faults.apply = clocks.wrap("sensors", loop.sensor_faults.apply)
        link.answer = clocks.wrap("controller", link.answer)
        loop.metrics.record = clocks.wrap("metrics", loop.metrics.record)
        if recorder:
            for name in ("truth", "commands", "internals", "ee_error", "status", "event"):
                setattr(recorder, name, clocks.wrap("log", getattr(recorder, name)))
        make_failsafe = loop.make_failsafe

        def timed_failsafe(start_clock):
            failsafe = make_failsafe(start_clock)
            failsafe.commands = clocks.wrap("failsafe", failsafe.commands)
            return failsafe
        loop.make_failsafe = timed_failsafe
        t0 = time.perf_counter()
        loop.run = clocks.wrap("loop", loop.run)
        summary = loop.run()
        wall = time.perf_counter() - t0
        if recorder:
            recorder.finish(summary)
    ticks = len(loop.metrics.t_s)
    parts_us = {part: s / ticks * 1e6 for part, s in clocks.seconds.items()}
    return {"ticks": ticks, "tick_us": wall / ticks * 1e6, "parts_us": parts_us,
            "stable": summary["stable"]}


def tick_in_aba_units(cfg, controller_spec: str | None = None, log: bool = False) -> dict:
    """`tick_parts` beside the ABA unit measured just before and just after (their mean)."""
    before = aba_cost_us(cfg)
    parts = tick_parts(cfg, controller_spec, log)
    aba_us = (before + aba_cost_us(cfg)) / 2
    return parts | {"aba_us": aba_us, "tick_aba": parts["tick_us"] / aba_us,
                    "parts_aba": {k: v / aba_us for k, v in parts["parts_us"].items()}}


def tick_cpu_in_aba_units(cfg, log: bool = False, controller_spec: str | None = None) -> dict:
    """The in-process tick in ABA units of this process's CPU time (process_time: what
    other processes on the machine take is not counted): the CPU time of `run_inproc` over
    cfg's flight a tick (with `log`, recorded to an MCAP file as `run` records it) over the
    median ABA call measured just before and just after it, two measures taken under the
    same load (a busy machine slows both: shared caches). `controller_spec`: a
    --controller to fly instead of the paper's controller. `quadarm-sitl bench` calls it
    once a repeat (`inproc_cpu_aba`)."""
    from quadarm_sitl.flight.controllers import build_controller
    from quadarm_sitl.flight.inputs import flight_start
    from quadarm_sitl.flight.inproc import run_inproc
    from quadarm_sitl.flightlog.recorder import FlightRecorder

    before = aba_cost_us(cfg, clock=time.process_time)
    flown = [0]
    start = flight_start(cfg)
    controller = build_controller(cfg, controller_spec, start.reference)
    with tempfile.TemporaryDirectory() as tmp:
        recorder = FlightRecorder(Path(tmp) / "tick.mcap", {}, cfg.seed, "inproc") \
            if log else None
        t0 = time.process_time()
        summary = run_inproc(cfg, on_tick=lambda k, n: flown.__setitem__(0, k + 1),
                             recorder=recorder, controller=controller, start=start)
        if recorder:
            recorder.finish(summary)
        tick_us = (time.process_time() - t0) / flown[0] * 1e6
    aba_us = (before + aba_cost_us(cfg, clock=time.process_time)) / 2
    return {"tick_cpu_us": tick_us, "aba_cpu_us": aba_us, "tick_aba": tick_us / aba_us}
