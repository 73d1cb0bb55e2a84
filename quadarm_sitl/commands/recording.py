"""What a flight is recorded to: the flight log of --log, and the live view of --live
(the recorder's stream to a Foxglove WebSocket server)."""

from __future__ import annotations

import sys

from quadarm_sitl.config import config_record


def default_log_path() -> str:
    import time
    return time.strftime("runs/%Y%m%d-%H%M%S.mcap")


def flight_recorder(args, cfg, transport: str, live=None):
    """The flight recorder for --log PATH (default runs/<time>.mcap) and the live sink;
    with --no-log the live sink's alone, None without one."""
    path = None if getattr(args, "no_log", False) else getattr(args, "log", None)
    if path is None and live is None:
        return None
    from quadarm_sitl.flightlog.recorder import FlightRecorder
    return FlightRecorder(path, config_record(cfg), cfg.seed, transport,
                          mode=args.mode if transport == "wire" else None, live=live)


def live_sink(args):
    """The live sink of --live (a server here) or --live-fd (the relay's end), else None;
    raises LiveError when the server cannot start."""
    if getattr(args, "live_fd", None) is not None:
        from quadarm_sitl.flightlog.live import LiveFeed
        return LiveFeed(args.live_fd)
    if getattr(args, "live", None) is None:
        return None
    from quadarm_sitl.flightlog.live import LiveView
    view = LiveView(args.live_host, args.live)
    say_live(view.url)
    return view


def say_live(url: str) -> None:
    from quadarm_sitl.flightlog.live import layout_path
    print(f"quadarm-sitl: live view on {url} (Foxglove: Open connection, Foxglove "
          f"WebSocket; layout: {layout_path()})", file=sys.stderr)
