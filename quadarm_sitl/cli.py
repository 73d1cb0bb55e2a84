"""Command line: `quadarm-sitl run ...`."""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import asdict

from quadarm_sim.tomlcheck import ConfigError

from quadarm_sitl.config import check_instance, load_run_config
from quadarm_sitl.config.faults import Faults, parse_fault_options
from quadarm_sitl.flight.summary import format_summary, write_summary

EXIT_DIVERGED = 1
EXIT_CONFIG = 2
EXIT_PROCESS_DIED = 3
EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141          # 128 + SIGPIPE: what a tool killed by a closed pipe returns


def _progress(total_s: float, enabled: bool):
    from tqdm import tqdm
    return tqdm(total=round(total_s, 2), unit="sim s", disable=not enabled,
                bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]")


def _load(args):
    try:
        cfg = load_run_config(args.config, overrides={
            "gains": args.gains, "conditions": args.conditions, "seed": args.seed,
            "scenario": args.scenario, "faults": parse_fault_options(args.fault)})
        check_instance(cfg.wire, args.instance or 0)
        return cfg
    except ConfigError as exc:
        _config_error(exc)
        return None


def _config_error(message) -> None:
    print(f"quadarm-sitl: configuration error: {message}", file=sys.stderr)


def fault_keys(faults: Faults) -> list[str]:
    """The `--fault` keys of what `faults` injects: `udp.loss` when both directions have
    it alike, `udp.sim_to_controller.loss` when one has it."""
    keys = []
    for bus in ("udp", "can"):
        down = asdict(faults.stream(f"{bus}.sim_to_controller"))
        up = asdict(faults.stream(f"{bus}.controller_to_sim"))
        for name in down:
            if down[name] and down[name] == up[name]:
                keys.append(f"{bus}.{name}")
                continue
            if down[name]:
                keys.append(f"{bus}.sim_to_controller.{name}")
            if up[name]:
                keys.append(f"{bus}.controller_to_sim.{name}")
    for key, value in (("sensor.pose_dropout_s", faults.pose_dropout_s),
                       ("sensor.joint_dropout_s", faults.joint_dropout_s),
                       ("kill.controller_at_s", faults.kill_controller_at_s),
                       ("kill.simulator_at_s", faults.kill_simulator_at_s)):
        if value is not None:
            keys.append(key)
    return keys


def _common_argv(args) -> list[str]:
    out = []
    for flag in ("config", "scenario", "conditions", "gains", "seed", "instance",
                 "can_interface", "mode", "controller"):
        value = getattr(args, flag, None)
        if value is not None:
            out += [f"--{flag.replace('_', '-')}", str(value)]
    for fault in args.fault or []:
        out += ["--fault", fault]
    return out


def _wire(cfg, args):
    from quadarm_sitl.wire.links import resolve_can_interface
    wire = cfg.wire.for_instance(args.instance or 0)
    if args.can_interface:
        from dataclasses import replace
        wire = replace(wire, can_interface=args.can_interface)
    return wire, resolve_can_interface(wire)


def cmd_sim(args) -> int:
    cfg = _load(args)
    if cfg is None:
        return EXIT_CONFIG
    from quadarm_sitl.wire.pair import ControllerWatch
    from quadarm_sitl.wire.simulator import Simulator
    controller = ControllerWatch(args.controller_pid) if args.controller_report else None
    wire, interface = _wire(cfg, args)
    recorder = _recorder(args, cfg, "wire")
    sim = Simulator(cfg, wire, interface, recorder)
    _on_stop_signals(lambda name: setattr(sim, "stop_requested", name))
    dt = sim.dt
    every = max(1, round(0.5 / dt))
    try:
        with _progress(cfg.scenario.duration_s, args.progress) as bar:
            def on_tick(k: int, n: int) -> None:
                if (k + 1) % every == 0 or k + 1 == n:
                    bar.n = round((k + 1) * dt, 2)
                    bar.refresh()
            summary = sim.run(args.mode, on_tick, trace_path=args.trace)
    except BaseException:
        if recorder:
            recorder.finish()
        raise
    finally:
        sim.close()
    summary = _final_summary(summary, interface, args.controller_report, controller)
    if recorder:
        recorder.finish(summary)
    if args.summary:
        write_summary(summary, args.summary)
    if summary["interrupted"]:
        return EXIT_INTERRUPTED
    return 0 if summary["stable"] else EXIT_DIVERGED


def _final_summary(summary: dict, interface: str, controller_report, controller) -> dict:
    """The simulator's summary as the log and --summary get it: with the joint bus's
    interface, and, given --controller-report, merged with the controller's report (waited
    for a few seconds at most, not at all once the controller has ended), as `run` would
    merge it: the run's final summary."""
    summary["wire"]["can_interface"] = interface
    if not controller_report:
        return summary
    from quadarm_sitl.wire.pair import await_controller_report, merge
    try:
        return merge(summary, await_controller_report(controller_report, controller))
    finally:
        controller.close()


def _recorder(args, cfg, transport: str):
    """The flight recorder for --log PATH (default runs/<time>.mcap), None with --no-log."""
    if getattr(args, "no_log", False) or not getattr(args, "log", None):
        return None
    from quadarm_sitl.flightlog.recorder import FlightRecorder
    return FlightRecorder(args.log, cfg.to_dict(), cfg.seed, transport,
                          mode=args.mode if transport == "wire" else None)


def default_log_path() -> str:
    import time
    return time.strftime("runs/%Y%m%d-%H%M%S.mcap")


def _sigterm_interrupts() -> None:
    """SIGTERM ends an in-process run like Ctrl-C (the log is finalised)."""
    import signal

    def handler(_signum, _frame):
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, handler)


def _on_stop_signals(stop) -> None:
    """SIGINT and SIGTERM end the run at the next tick (the summary is still written)."""
    import signal

    def handler(signum, _frame):
        stop(signal.Signals(signum).name)
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def cmd_controller(args) -> int:
    cfg = _load(args)
    if cfg is None:
        return EXIT_CONFIG
    from quadarm_sitl.wire.controller_node import ControllerNode, SimulatorSilent
    controller = _controller(cfg, args)
    if controller is None:
        return EXIT_CONFIG
    wire, interface = _wire(cfg, args)
    node = ControllerNode(cfg, wire, interface, mode=args.mode, controller=controller)
    stopped = []
    _on_stop_signals(lambda name: (stopped.append(name), setattr(node, "finished", True)))
    try:
        report = node.serve()
    except SimulatorSilent as exc:
        print(f"quadarm-sitl controller: {exc}; exiting", file=sys.stderr)
        report, rc = node.report(), 3
    else:
        rc = 0
    finally:
        node.close()
    if args.report:
        write_summary(report, args.report)
    return EXIT_INTERRUPTED if stopped else rc


def _controller(cfg, args):
    """The controller --controller names (default: the paper's), or None after a
    one-line error."""
    from quadarm_sitl.flight.controllers import build_controller
    try:
        return build_controller(cfg, getattr(args, "controller", None))
    except ConfigError as exc:
        _config_error(exc)
        return None


def cmd_run(args) -> int:
    if args.log is None and not args.no_log:
        args.log = default_log_path()
    cfg = _load(args)
    if cfg is None:
        return EXIT_CONFIG
    if args.transport == "wire":
        return _run_wire(cfg, args)
    if fault_keys(cfg.faults):
        _config_error(f"{', '.join(fault_keys(cfg.faults))}: faults act on the wire run only "
                      "(the simulator and controller processes inject them); the in-process "
                      "run applies none: drop them or fly with --transport wire")
        return EXIT_CONFIG
    from quadarm_sitl.flight.inproc import run_inproc
    controller = _controller(cfg, args)
    if controller is None:
        return EXIT_CONFIG
    dt = 1.0 / cfg.conditions.control_rate_hz
    every = max(1, round(0.5 / dt))
    with _progress(cfg.scenario.duration_s, not args.quiet and sys.stderr.isatty()) as bar:
        def on_tick(k: int, n: int) -> None:
            if (k + 1) % every == 0 or k + 1 == n:
                bar.n = round((k + 1) * dt, 2)
                bar.refresh()
        recorder = _recorder(args, cfg, "inproc")
        stop = []                # a signal ends the run at the next tick, never mid-write
        _on_stop_signals(stop.append)
        summary = None
        try:
            summary = run_inproc(cfg, on_tick=on_tick, trace_path=args.trace, recorder=recorder,
                                 stop_requested=lambda: stop[0] if stop else None,
                                 controller=controller)
        finally:
            if recorder:
                recorder.finish(summary)
    return _end_of_run(summary, args, logged=recorder is not None)


def _end_of_run(summary: dict, args, logged: bool) -> int:
    """Write the summary file, then print: a closed stdout cannot cost the file."""
    if args.summary:
        write_summary(summary, args.summary)
    print(format_summary(summary))
    if args.summary:
        print(f"  summary written to {args.summary}")
    if logged:
        print(f"  flight log: {args.log} (quadarm-sitl analyze {args.log})")
    if summary.get("interrupted"):
        return EXIT_INTERRUPTED
    return 0 if summary["stable"] else EXIT_DIVERGED


def _run_wire(cfg, args) -> int:
    from quadarm_sitl.wire.pair import in_private_netns, merge, reexec_in_netns, run_pair
    _sigterm_interrupts()
    if args.controller and _controller(cfg, args) is None:     # fail before anything starts
        return EXIT_CONFIG
    _wire_cfg, interface = _wire(cfg, args)
    if interface == "udp_multicast" and not in_private_netns():
        return reexec_in_netns(sys.argv[1:] if args.argv is None else args.argv)
    common = _common_argv(args) + ["--can-interface", interface]
    sim_extra = (["--trace", args.trace] if args.trace else []) + \
        (["--log", args.log] if args.log and not args.no_log else [])
    rc, sim, controller = run_pair(common, sim_extra,
                                   progress=not args.quiet and sys.stderr.isatty())
    if sim is None:
        print(f"quadarm-sitl: the simulator left no summary (exit status {rc})", file=sys.stderr)
        return EXIT_PROCESS_DIED
    summary = merge(sim, controller)        # the simulator's, merged already when it could
    summary["wire"]["can_interface"] = interface
    return _end_of_run(summary, args, logged=bool(args.log and not args.no_log))


def _instance_number(text: str) -> int:
    """argparse type of --instance: a whole number, 0 or more."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"{n}: instances are numbered 0, 1, 2, ...")
    return n


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="run configuration TOML (default: the packaged run.toml)")
    p.add_argument("--scenario", help="scenario TOML, or builtin:paper_helix | builtin:short_hop")
    p.add_argument("--conditions", help="paper | ideal (or a name in the conditions file)")
    p.add_argument("--gains", help="default | delay_tolerant | table2 (or a profile in the gains file)")
    p.add_argument("--seed", type=int, help="random seed of the sensor noise")
    p.add_argument("--instance", type=_instance_number,
                   help="shift ports and CAN channel/group by N (0, 1, 2, ...)")
    p.add_argument("--can-interface", choices=["auto", "socketcan", "udp_multicast", "virtual"],
                   help="joint bus interface (default: from the config, auto)")
    p.add_argument("--fault", action="append", metavar="KEY=VALUE",
                   help="inject a fault, e.g. udp.loss=0.05, can.loss=0.05, udp.delay_s=0.02, "
                        "sensor.pose_dropout_s=[2,3], kill.controller_at_s=5 (repeatable)")
    p.add_argument("--controller", metavar="MODULE:CLASS",
                   help="the controller to fly: MODULE:CLASS or path/to/file.py:CLASS, a class "
                        "of the controller contract (docs/controllers.md); default: the paper's")
    p.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep",
                   help="lockstep: sim time advances when the controller has answered "
                        "(deterministic); realtime: paced by the wall clock")


def cmd_analyze(args) -> int:
    from pathlib import Path

    from quadarm_sitl.analysis.recompute import LogUnreadable, recompute_summary
    log = _read(args.log)
    if log is None:
        return EXIT_CONFIG
    try:
        summary = recompute_summary(log)
    except LogUnreadable as exc:
        print(f"quadarm-sitl analyze: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    out = Path(args.out or Path(args.log).with_suffix(""))
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"quadarm-sitl analyze: {out}: cannot create the output folder "
              f"({exc.strerror}); give another with --out", file=sys.stderr)
        return EXIT_CONFIG
    if log.recovered_from and not log.complete:
        print(f"quadarm-sitl: {args.log} is a recovered copy of {log.recovered_from}, a log "
              "cut short; analysing what it holds", file=sys.stderr)
    elif not log.complete:
        print(f"quadarm-sitl: {args.log} was cut short (no summary section); analysing what "
              f"it holds; `quadarm-sitl recover {args.log}` writes an indexed copy",
              file=sys.stderr)
    write_summary(summary, out / "summary.json")
    from quadarm_sitl.analysis.plots import write_plots
    from quadarm_sitl.analysis.report import write_report
    with _bar(args, "plots") as bar:
        plots = write_plots(log, out)
        bar.update(1)
    report = write_report(log, summary, plots, out)
    print(format_summary(summary))
    print(f"  analysis written to {out}/ (report: {report})")
    return 0


def _bar(args, what: str):
    from tqdm import tqdm
    return tqdm(total=1, desc=what, disable=args.quiet or not sys.stderr.isatty())


def _read(path):
    from quadarm_sitl.flightlog.reader import NotAFlightLog, read_log
    try:
        return read_log(path)
    except NotAFlightLog as exc:
        print(f"quadarm-sitl: {exc}", file=sys.stderr)
        return None


def cmd_export(args) -> int:
    from quadarm_sitl.flightlog.export import ExportError, check_exportable, export_can, export_tlog
    if not (args.tlog or args.candump or args.blf or args.asc):
        print("quadarm-sitl export: nothing to do (give --tlog, --candump, --blf or --asc)",
              file=sys.stderr)
        return EXIT_CONFIG
    can_outputs = [(path, ext) for path, ext in
                   ((args.candump, ".log"), (args.blf, ".blf"), (args.asc, ".asc")) if path]
    for path, ext in can_outputs:
        if not path.endswith(ext):
            print(f"quadarm-sitl export: {path} must end in {ext}", file=sys.stderr)
            return EXIT_CONFIG
    log = _read(args.log)
    if log is None:
        return EXIT_CONFIG
    try:
        check_exportable(log)
        if args.tlog:
            print(f"{args.tlog}: {export_tlog(log, args.tlog)} MAVLink messages")
        for path, _ext in can_outputs:
            print(f"{path}: {export_can(log, path)} CAN frames")
    except ExportError as exc:
        print(f"quadarm-sitl export: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    return 0


def cmd_recover(args) -> int:
    from quadarm_sitl.flightlog.reader import NotAFlightLog
    from quadarm_sitl.flightlog.recover import RecoverError, default_output, recover_log
    out = args.out or default_output(args.log)
    try:
        result = recover_log(args.log, out)
    except (NotAFlightLog, RecoverError) as exc:
        print(f"quadarm-sitl recover: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    print(_recovered_text(args.log, result))
    return 0


def _recovered_text(log, result) -> str:
    if result.messages:
        span = (f", log time {result.first_log_time_ns * 1e-9:.3f} .. "
                f"{result.last_log_time_ns * 1e-9:.3f} s")
    else:
        span = ""
    lines = [f"{result.path}: kept {result.messages} messages on {result.channels} channels"
             f"{span}, {result.metadata} metadata, {result.attachments} attachments "
             f"(indexed MCAP)"]
    if result.was_complete:
        lines.append(f"  {log} was complete already: the copy holds all of it")
    if result.orphan_messages:
        lines.append(f"  left out {result.orphan_messages} messages on channels the log "
                     "never declared")
    lines.append(f"  quadarm-sitl analyze {result.path}")
    return "\n".join(lines)


def cmd_bench(args) -> int:
    from pathlib import Path

    from quadarm_sitl.bench import markdown, run_bench
    result = run_bench(Path(args.out), args.quick, args.repeats)
    print(markdown(result))
    print(f"bench written to {args.out}/bench.json and bench.md")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="quadarm-sitl", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="fly the scenario and print a summary")
    run.add_argument("--transport", choices=["wire", "inproc"], default="wire",
                     help="wire: simulator and controller processes over MAVLink/UDP and "
                          "the CAN joint bus (default); inproc: both in one process")
    _add_run_options(run)
    run.add_argument("--summary", help="write the summary JSON here")
    run.add_argument("--trace", help="write the true EE trajectory here (.npz)")
    run.add_argument("--log", default=None,
                     help="flight log (MCAP); default runs/<date>-<time>.mcap")
    run.add_argument("--no-log", action="store_true", help="do not record the flight")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=cmd_run, argv=None)
    sim = sub.add_parser("sim", help="the simulator process (plant and sensors)")
    _add_run_options(sim)
    sim.add_argument("--summary", help="write the summary JSON here")
    sim.add_argument("--progress", action="store_true", help="show a progress bar")
    sim.add_argument("--trace", help="write the true EE trajectory here (.npz)")
    sim.add_argument("--log", help="record the flight to this MCAP file")
    sim.add_argument("--controller-report", metavar="PATH",
                     help="the controller's --report: waited for after the flight (a few "
                          "seconds at most) and merged into the summary and the log")
    sim.add_argument("--controller-pid", type=int, metavar="PID",
                     help="the controller's process: once it has ended, its report is "
                          "not waited for")
    sim.set_defaults(func=cmd_sim)
    ctl = sub.add_parser("controller", help="the controller process (the paper's controller)")
    _add_run_options(ctl)
    ctl.add_argument("--report", help="write the controller's report JSON here")
    ctl.set_defaults(func=cmd_controller)
    an = sub.add_parser("analyze", help="metrics, plots and a report from a flight log alone")
    an.add_argument("log", help="the flight log (.mcap)")
    an.add_argument("--out", help="output folder (default: the log's name without .mcap)")
    an.add_argument("--quiet", action="store_true")
    an.set_defaults(func=cmd_analyze)
    ex = sub.add_parser("export", help="the log's wire traffic to tlog / candump / BLF / ASC")
    ex.add_argument("log", help="the flight log (.mcap)")
    ex.add_argument("--tlog", help="MAVLink traffic to this .tlog")
    ex.add_argument("--candump", help="joint-bus frames to this candump .log")
    ex.add_argument("--blf", help="joint-bus frames to this .blf")
    ex.add_argument("--asc", help="joint-bus frames to this .asc")
    ex.set_defaults(func=cmd_export)
    rc = sub.add_parser("recover", help="rewrite a log cut short by a kill as a complete, "
                                        "indexed MCAP")
    rc.add_argument("log", help="the cut flight log (.mcap)")
    rc.add_argument("-o", "--out", help="the copy (default: <name>-recovered.mcap beside it)")
    rc.set_defaults(func=cmd_recover)
    be = sub.add_parser("bench", help="speed and steadiness against this machine's floor")
    be.add_argument("--out", default="bench", help="output folder (bench.json, bench.md)")
    be.add_argument("--quick", action="store_true", help="short flights and baselines")
    be.add_argument("--repeats", type=int, default=3, help="runs per figure (default 3)")
    be.set_defaults(func=cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        status = args.func(args)
        sys.stdout.flush()           # a closed pipe shows here at the latest, not at exit
    except BrokenPipeError:
        _stdout_to_devnull()
        return EXIT_BROKEN_PIPE
    return status


def _stdout_to_devnull() -> None:
    """The reader of stdout has gone (`... | head -2`): what is still buffered goes to
    /dev/null, so that Python's flush at exit does not fail again."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)


if __name__ == "__main__":
    sys.exit(main())
