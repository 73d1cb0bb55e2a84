"""The in-process run: plant, sensors and controller in one process, on the tick loop.

The reference every wire run must reproduce: the same `TickLoop` as the simulator's,
over an `InProcessLink` (the controller stepped directly, no wire, no quantisation).
"""

from __future__ import annotations

from typing import Callable

from quadarm_sitl.config import RunConfig
from quadarm_sitl.flight.controllers import build_controller
from quadarm_sitl.flight.inputs import FlightStart, flight_start
from quadarm_sitl.flight.loop import InProcessLink, TickLoop


def run_inproc(cfg: RunConfig, on_tick: Callable[[int, int], None] | None = None,
               trace_path=None, recorder=None,
               stop_requested: Callable[[], str | None] | None = None,
               controller=None, start: FlightStart | None = None,
               on_failure=None) -> dict:
    """Fly the scenario. `stop_requested()` (a signal's name, or None) is asked at every
    tick: a stop ends the run there, the summary says `interrupted`, the log is whole.
    `controller`: any object of the contract (quadarm_iface.controller; default: the
    paper's controller for cfg); `start`: the plant, sensors and reference (`flight_start`)
    that controller was built with, which the metrics then share (a tick's reference
    evaluated once); `on_failure`:
    called with the `ControllerFailure` when the controller fails."""
    start = flight_start(cfg) if start is None else start
    if controller is None:
        controller = build_controller(cfg, reference=start.reference)
    loop = TickLoop(cfg, InProcessLink(controller), recorder, stop_requested, on_tick,
                    start, on_failure)
    return loop.run(trace_path)
