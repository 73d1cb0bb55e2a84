"""The in-process run: plant, sensors and controller in one process, on the tick loop.

The reference every wire run must reproduce: the same `TickLoop` as the simulator's,
over an `InProcessLink` (the controller stepped directly, no wire, no quantisation).
"""

from __future__ import annotations

from typing import Callable

from quadarm_sitl.config import RunConfig
from quadarm_sitl.flight.controllers import build_controller
from quadarm_sitl.flight.inputs import reference_for
from quadarm_sitl.flight.loop import InProcessLink, TickLoop


def run_inproc(cfg: RunConfig, on_tick: Callable[[int, int], None] | None = None,
               trace_path=None, recorder=None,
               stop_requested: Callable[[], str | None] | None = None,
               controller=None, reference=None, on_failure=None) -> dict:
    """Fly the scenario. `stop_requested()` (a signal's name, or None) is asked at every
    tick: a stop ends the run there, the summary says `interrupted`, the log is whole.
    `controller`: any object of the contract (quadarm_iface.controller; default: the
    paper's controller for cfg); `reference`: the desired EE trajectory that controller was
    given, which the metrics then share (a tick's reference evaluated once); `on_failure`:
    called with the `ControllerFailure` when the controller fails."""
    if controller is None:
        reference = reference_for(cfg) if reference is None else reference
        controller = build_controller(cfg, reference=reference)
    loop = TickLoop(cfg, InProcessLink(controller), recorder, stop_requested, on_tick,
                    reference, on_failure)
    return loop.run(trace_path)
