"""The signals that end a run: SIGINT (Ctrl-C) and SIGTERM."""

from __future__ import annotations

import signal


def stop_signals_interrupt() -> None:
    """SIGTERM ends an in-process run like Ctrl-C (the log is finalised). Either is also
    kept in quadarm_sitl.exits.STOP_SIGNALS, for the loops that look there
    (raise_if_stopped): a KeyboardInterrupt raised inside a garbage-collection callback
    is lost."""
    from quadarm_sitl.exits import STOP_SIGNALS

    def handler(signum, _frame):
        STOP_SIGNALS.append(signal.Signals(signum).name)
        raise KeyboardInterrupt
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def on_stop_signals(stop) -> None:
    """SIGINT and SIGTERM end the run at the next tick (the summary is still written)."""
    def handler(signum, _frame):
        stop(signal.Signals(signum).name)
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
