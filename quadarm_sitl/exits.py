"""The exit statuses of quadarm-sitl's commands (README, "Exit statuses"), stated once."""

EXIT_SETTLED = 0                # flown to its end, stable, the final EE errors in the band
EXIT_DIVERGED = 1               # a divergence limit crossed, or the failsafe ended the flight
EXIT_CONFIG = 2                 # bad configuration or usage: nothing flew
EXIT_PROCESS_DIED = 3           # a process of the wire run ended without its report (the
                                # controller process: the simulator went silent)
EXIT_CONTROLLER_FAILED = 4      # the controller's step raised or returned no valid commands
EXIT_UNSETTLED = 5              # stable, but the final EE errors outside the [settled] band
EXIT_INTERRUPTED = 130          # SIGINT / SIGTERM: the run ended at the next tick
EXIT_BROKEN_PIPE = 141          # 128 + SIGPIPE: what a tool killed by a closed pipe returns


# The stop signals a command's handler received (commands/signals.py, stop_signals_interrupt).
# The handler raises KeyboardInterrupt at once; but a signal that lands while Python runs a
# garbage-collection callback (SQLAlchemy's, under Optuna) has its KeyboardInterrupt
# "ignored" there, so the loops of a sweep and a tune also look here at each turn.
STOP_SIGNALS: list[str] = []


def raise_if_stopped() -> None:
    """KeyboardInterrupt when a stop signal has come (its first raise may have been lost)."""
    if STOP_SIGNALS:
        raise KeyboardInterrupt
