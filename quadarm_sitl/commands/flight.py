"""`quadarm-sitl run`, `sim` and `controller`: a flight in process, or the two processes
of the wire (alone, or as a pair that `run` starts)."""

from __future__ import annotations

import contextlib
import sys

from quadarm_sitl.commands.loading import (load_controller, load_run, say_config_error,
                                           wire_and_interface)
from quadarm_sitl.commands.options import common_argv, controller_argv, fault_keys
from quadarm_sitl.commands.printing import (end_of_run, exit_status, progress_bar,
                                            say_controller_failure)
from quadarm_sitl.commands.recording import default_log_path, flight_recorder, live_sink, say_live
from quadarm_sitl.commands.signals import on_stop_signals, stop_signals_interrupt
from quadarm_sitl.exits import (EXIT_CONFIG, EXIT_CONTROLLER_FAILED, EXIT_INTERRUPTED,
                                EXIT_PROCESS_DIED)
from quadarm_sitl.flight.summary import write_summary


def cmd_sim(args) -> int:
    cfg = load_run(args)
    if cfg is None:
        return EXIT_CONFIG
    from quadarm_sitl.flight.loop import TickLoop
    from quadarm_sitl.wire.reports import ControllerWatch
    from quadarm_sitl.wire.sim_links import LockstepLink, RealtimeLink
    from quadarm_sitl.wire.simulator import Simulator
    controller = ControllerWatch(args.controller_pid) if args.controller_pid else None
    wire, interface = wire_and_interface(cfg)
    live = _live_or_none(args)
    if live is False:
        return EXIT_CONFIG
    recorder = flight_recorder(args, cfg, "wire", live)
    dt = cfg.dt_s
    every = max(1, round(0.5 / dt))
    with recorder or contextlib.nullcontext():       # finished however the run ends
        with Simulator(cfg, wire, interface, recorder,
                       gcs_fd=getattr(args, "gcs_fd", None)) as sim, \
                progress_bar(cfg.scenario.duration_s, args.progress) as bar:
            on_stop_signals(lambda name: setattr(sim, "stop_requested", name))

            def on_tick(k: int, n: int) -> None:
                if (k + 1) % every == 0 or k + 1 == n:
                    bar.n = round((k + 1) * dt, 2)
                    bar.refresh()
            link = (RealtimeLink(sim) if args.mode == "realtime"
                    else LockstepLink(sim, controller))
            loop = TickLoop(cfg, link, recorder, lambda: sim.stop_requested, on_tick)
            summary = loop.run(args.trace)
        summary = _final_summary(summary, interface, args.controller_report, controller)
        if recorder:
            recorder.finish(summary)
    if live is not None:
        live.close()
    if args.summary:
        write_summary(summary, args.summary)
    return exit_status(summary)


def _live_or_none(args):
    """The live sink (None without --live), or False after a one-line error."""
    from quadarm_sitl.flightlog.live import LiveError
    try:
        return live_sink(args)
    except LiveError as exc:
        say_config_error(str(exc))
        return False


def _final_summary(summary: dict, interface: str, controller_report, controller) -> dict:
    """The simulator's summary as the log and --summary get it: with the joint bus's
    interface, and, given --controller-report, merged with the controller's report (waited
    for a few seconds at most, not at all once the controller has ended), as `run` would
    merge it: the run's final summary."""
    summary["wire"]["can_interface"] = interface
    try:
        if not controller_report:
            return summary
        from quadarm_sitl.wire.reports import await_controller_report, merge
        return merge(summary, await_controller_report(controller_report, controller))
    finally:
        if controller is not None:
            controller.close()


def cmd_controller(args) -> int:
    cfg = load_run(args)
    if cfg is None:
        return EXIT_CONFIG
    from quadarm_sitl.wire.controller_node import ControllerNode, SimulatorSilent
    controller = load_controller(cfg)
    if controller is None:
        return EXIT_CONFIG
    wire, interface = wire_and_interface(cfg)
    stopped = []
    with ControllerNode(cfg, wire, interface, mode=args.mode, controller=controller) as node:
        on_stop_signals(lambda name: (stopped.append(name), setattr(node, "finished", True)))
        try:
            report, rc = node.serve(), 0
        except SimulatorSilent as exc:
            print(f"quadarm-sitl controller: {exc}; exiting", file=sys.stderr)
            report, rc = node.report(), EXIT_PROCESS_DIED
    if node.failure is not None:
        say_controller_failure(node.failure, args, "quadarm-sitl controller")
        report["failure"] = node.failure.reason
        rc = EXIT_CONTROLLER_FAILED
    if args.report:
        write_summary(report, args.report)
    return EXIT_INTERRUPTED if stopped else rc


def cmd_run(args) -> int:
    if args.log is None and not args.no_log:
        args.log = default_log_path()
    cfg = load_run(args)
    if cfg is None:
        return EXIT_CONFIG
    if args.transport == "wire":
        return _run_wire(cfg, args)
    if getattr(args, "gcs", None):
        say_config_error("--gcs: the ground station is on the wire run only (the simulator "
                      "process sends to it): fly with --transport wire")
        return EXIT_CONFIG
    if fault_keys(cfg.faults):
        say_config_error(f"{', '.join(fault_keys(cfg.faults))}: faults act on the wire run only "
                      "(the simulator and controller processes inject them); the in-process "
                      "run applies none: drop them or fly with --transport wire")
        return EXIT_CONFIG
    from quadarm_sitl.flight.inproc import run_inproc
    from quadarm_sitl.flight.inputs import flight_start
    start = flight_start(cfg)
    controller = load_controller(cfg, start.reference)
    if controller is None:
        return EXIT_CONFIG
    live = _live_or_none(args)
    if live is False:
        return EXIT_CONFIG
    dt = cfg.dt_s
    every = max(1, round(0.5 / dt))
    with progress_bar(cfg.scenario.duration_s, not args.quiet and sys.stderr.isatty()) as bar:
        def on_tick(k: int, n: int) -> None:
            if (k + 1) % every == 0 or k + 1 == n:
                bar.n = round((k + 1) * dt, 2)
                bar.refresh()
        recorder = flight_recorder(args, cfg, "inproc", live)
        stop = []                # a signal ends the run at the next tick, never mid-write
        on_stop_signals(stop.append)
        summary = None
        try:
            summary = run_inproc(cfg, on_tick=on_tick, trace_path=args.trace, recorder=recorder,
                                 stop_requested=lambda: stop[0] if stop else None,
                                 controller=controller, start=start,
                                 on_failure=lambda f: say_controller_failure(f, args,
                                                                             "quadarm-sitl"))
        finally:
            if recorder:
                recorder.finish(summary)
            if live is not None:
                live.close()
    return end_of_run(summary, args, logged=recorder is not None and recorder.path is not None)


def _say_gcs(port: int) -> None:
    print(f"quadarm-sitl: ground station stream on udp 127.0.0.1:{port} "
          f"(mavproxy.py --master udpin:127.0.0.1:{port})", file=sys.stderr)


def _reexec_with_relays(argv: list[str], args) -> int:
    """The pair in its private namespace, the ground station and the live view on the
    host's side: a socketpair each, made here, one end passed down to the simulator
    (--gcs-fd, --live-fd), the other served by a thread of this process
    (quadarm_sitl.wire.pair.GcsRelay to 127.0.0.1:PORT; quadarm_sitl.flightlog.live.LiveRelay,
    the Foxglove server)."""
    from quadarm_sitl.flightlog.live import LiveError, LiveRelay
    from quadarm_sitl.wire.pair import GcsRelay, reexec_in_netns
    relays, extra = [], []
    try:
        if getattr(args, "live", None) is not None:
            try:
                live = LiveRelay(args.live_host, args.live)
            except LiveError as exc:
                say_config_error(str(exc))
                return EXIT_CONFIG
            relays.append(live)
            say_live(live.view.url)
            extra += ["--live-fd", str(live.inner.fileno())]
        if getattr(args, "gcs", None):
            gcs = GcsRelay(args.gcs)
            relays.append(gcs)
            _say_gcs(args.gcs)
            extra += ["--gcs-fd", str(gcs.inner.fileno())]
        fds = tuple(r.inner.fileno() for r in relays)
        return reexec_in_netns([*argv, *extra], pass_fds=fds)
    finally:
        for relay in relays:
            relay.close()


def _run_wire(cfg, args) -> int:
    from quadarm_sitl.wire.pair import in_private_netns, reexec_in_netns, run_pair
    from quadarm_sitl.wire.reports import merge
    stop_signals_interrupt()
    if args.controller and load_controller(cfg) is None:     # fail before anything starts
        return EXIT_CONFIG
    _wire_cfg, interface = wire_and_interface(cfg)
    gcs, gcs_fd = getattr(args, "gcs", None), getattr(args, "gcs_fd", None)
    live, live_fd = getattr(args, "live", None), getattr(args, "live_fd", None)
    if interface == "udp_multicast" and not in_private_netns():
        argv = sys.argv[1:] if args.argv is None else args.argv
        if not gcs and live is None:
            return reexec_in_netns(argv)
        return _reexec_with_relays(argv, args)
    common = common_argv(args) + ["--can-interface", interface]
    sim_extra = (["--trace", args.trace] if args.trace else []) + \
        (["--log", args.log] if args.log and not args.no_log else [])
    sim_fds = ()
    if gcs_fd is not None:                  # the relay's end (the run in the host's namespace)
        sim_extra += ["--gcs-fd", str(gcs_fd)]
        sim_fds = (gcs_fd,)
    elif gcs:                               # no namespace between (vcan, or made already)
        sim_extra += ["--gcs", str(gcs)]
        _say_gcs(gcs)
    if live_fd is not None:                 # the live relay's end, as the ground station's
        sim_extra += ["--live-fd", str(live_fd)]
        sim_fds = (*sim_fds, live_fd)
    elif live is not None:                  # the simulator serves the live view itself
        sim_extra += ["--live", str(live), "--live-host", args.live_host]
    rc, sim, controller = run_pair(common, sim_extra,
                                   progress=not args.quiet and sys.stderr.isatty(),
                                   sim_fds=sim_fds,
                                   controller_extra=controller_argv(args))
    if sim is None:
        print(f"quadarm-sitl: the simulator left no summary (exit status {rc})", file=sys.stderr)
        return EXIT_PROCESS_DIED
    summary = merge(sim, controller)        # the simulator's, merged already when it could
    summary["wire"]["can_interface"] = interface
    return end_of_run(summary, args, logged=bool(args.log and not args.no_log))


