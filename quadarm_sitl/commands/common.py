"""What the commands share: the run options, loading the configuration and the
controller, the signals that end a run, the exit codes, the end-of-run print."""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from quadarm_sim.tomlcheck import ConfigError

from quadarm_sitl.config import check_instance, config_record, load_run_config
from quadarm_sitl.config.faults import Faults, parse_fault_options
from quadarm_sitl.config.files import VEHICLES
from quadarm_sitl.flight.summary import format_summary, format_verdict, write_summary

from quadarm_sitl.exits import (EXIT_BROKEN_PIPE, EXIT_CONFIG, EXIT_CONTROLLER_FAILED,  # noqa: F401
                                EXIT_DIVERGED, EXIT_INTERRUPTED, EXIT_PROCESS_DIED,
                                EXIT_UNSETTLED)


def _progress(total_s: float, enabled: bool):
    from tqdm import tqdm
    return tqdm(total=round(total_s, 2), unit="sim s", disable=not enabled,
                bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]")




def vehicle_overrides(vehicle: str | None, gains: str | None) -> dict:
    """The run-file keys --vehicle sets: `vehicle`, and `gains` from VEHICLES unless
    --gains was given. A path is made absolute (the command line's paths are the
    caller's, not the run file's folder's)."""
    if vehicle is None:
        return {"gains": gains}
    if vehicle in VEHICLES:
        ref, profile = VEHICLES[vehicle]
        return {"vehicle": ref, "gains": gains if gains is not None else profile}
    ref = vehicle if vehicle.startswith("builtin:") else str(Path(vehicle).absolute())
    return {"vehicle": ref, "gains": gains}


def _load(args):
    try:
        cfg = load_run_config(args.config, overrides={
            **vehicle_overrides(getattr(args, "vehicle", None), args.gains),
            "conditions": args.conditions, "seed": args.seed,
            "scenario": _callers_scenario(args), "faults": parse_fault_options(args.fault),
            "gains_file": _absolute(getattr(args, "gains_file", None)),
            "controller": _absolute_controller(getattr(args, "controller", None))})
        check_instance(cfg.wire, args.instance or 0)
        return replace(cfg, wire=_flown_wire(cfg.wire, args))
    except ConfigError as exc:
        _config_error(exc)
        return None


def _absolute(path: str | None) -> str | None:
    """A file named on the command line is the caller's: relative to the current folder,
    not to the run file's."""
    if path is None or path.startswith("builtin:"):
        return path
    return str(Path(path).absolute())


def _callers_scenario(args) -> str | None:
    """--scenario FILE is the caller's file: made absolute when a run file is given (its
    references are read from its own folder), else left as typed (read from the current
    folder, and named so in its errors)."""
    return _absolute(args.scenario) if args.config else args.scenario


def _absolute_controller(spec: str | None) -> str | None:
    """--controller path/to/file.py:CLASS with the file made absolute (as _absolute)."""
    if spec is None:
        return None
    where, sep, name = spec.rpartition(":")
    return f"{_absolute(where)}:{name}" if sep and where.endswith(".py") else spec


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
    """The run options the command line gave, as both child processes take them."""
    return _child_argv(args, "both")


def _controller_argv(args) -> list[str]:
    """The run options for the controller process alone (--debug)."""
    return _child_argv(args, "controller")


def _child_argv(args, to: str) -> list[str]:
    out = []
    for option in RUN_OPTIONS:
        if option.to == to:
            out += option.argv(getattr(args, option.dest, None))
    return out


def _flown_wire(wire, args):
    """The run file's [wire] with the command line's --instance, --can-interface,
    --no-telemetry and --gcs: applied when the configuration loads, so that what the
    summary, the failsafe and the log record is what flew."""
    wire = wire.for_instance(args.instance or 0)
    if getattr(args, "can_interface", None):
        wire = replace(wire, can_interface=args.can_interface)
    if getattr(args, "no_telemetry", False):
        wire = replace(wire, telemetry=False)
    if getattr(args, "gcs", None):
        wire = replace(wire, gcs_port=args.gcs)       # as given: --instance does not shift it
    return wire


def _wire(cfg):
    """The wire that flies (cfg.wire, the command line applied by _load) and the joint
    bus's interface resolved."""
    from quadarm_sitl.wire.links import resolve_can_interface
    return cfg.wire, resolve_can_interface(cfg.wire)


def _recorder(args, cfg, transport: str, live=None):
    """The flight recorder for --log PATH (default runs/<time>.mcap) and the live sink;
    with --no-log the live sink's alone, None without one."""
    path = None if getattr(args, "no_log", False) else getattr(args, "log", None)
    if path is None and live is None:
        return None
    from quadarm_sitl.flightlog.recorder import FlightRecorder
    return FlightRecorder(path, config_record(cfg), cfg.seed, transport,
                          mode=args.mode if transport == "wire" else None, live=live)


def default_log_path() -> str:
    import time
    return time.strftime("runs/%Y%m%d-%H%M%S.mcap")


def _stop_signals_interrupt() -> None:
    """SIGTERM ends an in-process run like Ctrl-C (the log is finalised). Either is also
    kept in quadarm_sitl.exits.STOP_SIGNALS, for the loops that look there
    (raise_if_stopped): a KeyboardInterrupt raised inside a garbage-collection callback
    is lost."""
    import signal

    from quadarm_sitl.exits import STOP_SIGNALS

    def handler(signum, _frame):
        STOP_SIGNALS.append(signal.Signals(signum).name)
        raise KeyboardInterrupt
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def _on_stop_signals(stop) -> None:
    """SIGINT and SIGTERM end the run at the next tick (the summary is still written)."""
    import signal

    def handler(signum, _frame):
        stop(signal.Signals(signum).name)
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def _controller(cfg, args, reference=None):
    """The controller --controller names (default: the paper's), or None after a
    one-line error."""
    from quadarm_sitl.flight.controllers import build_controller
    try:
        return build_controller(cfg, reference=reference)
    except ConfigError as exc:
        _config_error(exc)
        return None


def _end_of_run(summary: dict, args, logged: bool) -> int:
    """Write the summary file, then print (with --quiet the verdict line alone): a closed
    stdout cannot cost the file."""
    if args.summary:
        write_summary(summary, args.summary)
    if getattr(args, "quiet", False):
        print(format_verdict(summary))
        return exit_status(summary)
    print(format_summary(summary))
    if args.summary:
        print(f"  summary written to {args.summary}")
    if logged:
        print(f"  flight log: {args.log} (quadarm-sitl analyze {args.log})")
    return exit_status(summary)


def exit_status(summary: dict) -> int:
    """A flight's exit status (README, "Exit statuses"): 130 interrupted, 4 the controller
    failed, 1 diverged (a divergence limit or the failsafe), 5 stable but not settled, 0
    stable and settled."""
    if summary.get("interrupted"):
        return EXIT_INTERRUPTED
    if summary.get("controller_failed"):
        return EXIT_CONTROLLER_FAILED
    if not summary["stable"]:
        return EXIT_DIVERGED
    return 0 if summary.get("settled", True) else EXIT_UNSETTLED


def say_controller_failure(failure, args, prog: str) -> None:
    """The controller's failure on stderr: the reason, and its traceback with --debug."""
    if getattr(args, "debug", False):
        print(failure.traceback.rstrip(), file=sys.stderr)
        print(f"{prog}: {failure.reason}", file=sys.stderr)
    else:
        print(f"{prog}: {failure.reason} (the traceback: --debug, or the flight log's "
              "/wire/events)", file=sys.stderr)


def _instance_number(text: str) -> int:
    """argparse type of --instance: a whole number, 0 or more."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"{n}: instances are numbered 0, 1, 2, ...")
    return n


@dataclass(frozen=True)
class RunOption:
    """One option of `run`, `sim` and `controller` (argparse's `add_argument(flag,
    **spec)`), and the child processes `run --transport wire` passes it to (`to`): "both",
    or "controller" alone."""
    flag: str
    spec: dict
    to: str = "both"

    @property
    def dest(self) -> str:
        return self.flag.removeprefix("--").replace("-", "_")

    def argv(self, value) -> list[str]:
        """The option as a child's command line has it, for the value `run` was given."""
        if self.spec.get("action") == "store_true":
            return [self.flag] if value else []
        if self.spec.get("action") == "append":
            return [a for item in value or [] for a in (self.flag, item)]
        return [] if value is None else [self.flag, str(value)]


VEHICLE_OPTION = RunOption("--vehicle", dict(
    metavar="paper|pelican|PATH",
    help="the vehicle: paper (the paper's, builtin:vehicle), pelican (a physical Pelican, "
         "builtin:pelican; gains `pelican` unless --gains) or a vehicle TOML "
         "(docs/vehicles.md); default: the run file's"))

RUN_OPTIONS = (
    RunOption("--config", dict(help="run configuration TOML (default: the packaged run.toml)")),
    RunOption("--scenario", dict(help="scenario TOML (docs/scenarios.md), or builtin:NAME "
                                      "(`quadarm-sitl scenarios` lists them); default "
                                      "builtin:paper_helix")),
    RunOption("--conditions", dict(help="paper | ideal (or a name in the conditions file)")),
    RunOption("--gains", dict(help="default | lagfree | delay_tolerant | table2 | pelican | "
                                   "tuned (or a profile in the gains file)")),
    VEHICLE_OPTION,
    RunOption("--gains-file", dict(
        metavar="PATH", help="the gains file --gains names a profile of (default: the "
                             "packaged gains.toml; e.g. the file `quadarm-sitl tune` writes)")),
    RunOption("--seed", dict(type=int, help="random seed of the sensor noise")),
    RunOption("--instance", dict(type=_instance_number,
                                 help="shift ports and CAN channel/group by N (0, 1, 2, ...)")),
    RunOption("--can-interface", dict(choices=["auto", "socketcan", "udp_multicast", "virtual"],
                                      help="joint bus interface (default: from the config, "
                                           "auto)")),
    RunOption("--fault", dict(action="append", metavar="KEY=VALUE",
                              help="inject a fault, e.g. udp.loss=0.05, can.loss=0.05, "
                                   "udp.delay_s=0.02, sensor.pose_dropout_s=[2,3], "
                                   "kill.controller_at_s=5 (repeatable)")),
    RunOption("--no-telemetry", dict(action="store_true",
                                     help="the controller sends no DEBUG_FLOAT_ARRAY telemetry "
                                          "and the simulator does not wait for it (a firmware "
                                          "of your own; [wire] telemetry = false)")),
    RunOption("--controller", dict(
        metavar="MODULE:CLASS",
        help="the controller to fly: MODULE:CLASS or path/to/file.py:CLASS, a class of the "
             "controller contract (docs/controllers.md); default: the paper's")),
    RunOption("--mode", dict(choices=["lockstep", "realtime"], default="lockstep",
                             help="lockstep: sim time advances when the controller has "
                                  "answered (deterministic); realtime: paced by the wall "
                                  "clock")),
    RunOption("--debug", dict(action="store_true",
                              help="a failing controller's full traceback on stderr (the "
                                   "flight log has it in any case)"), to="controller"),
)


def _add_option(p: argparse.ArgumentParser, option: RunOption) -> None:
    p.add_argument(option.flag, **option.spec)


def _add_run_options(p: argparse.ArgumentParser) -> None:
    for option in RUN_OPTIONS:
        _add_option(p, option)
    if p.prog.split()[-1] in ("run", "sim"):
        _add_gcs_options(p)
        _add_live_options(p)


def add_vehicle_option(p: argparse.ArgumentParser) -> None:
    _add_option(p, VEHICLE_OPTION)


GCS_DEFAULT_PORT = 14550


def _port_number(text: str) -> int:
    """argparse type of --gcs: a UDP port, 1 to 65535."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 1 <= n <= 65535:
        raise argparse.ArgumentTypeError(f"{n}: a port is 1 to 65535")
    return n


def _live_port(text: str) -> int:
    """argparse type of --live: a TCP port, 0 (any free one, printed) to 65535."""
    return 0 if text == "0" else _port_number(text)


def _add_live_options(p: argparse.ArgumentParser) -> None:
    from quadarm_sitl.flightlog.live import DEFAULT_HOST, DEFAULT_PORT
    p.add_argument("--live", nargs="?", const=DEFAULT_PORT, type=_live_port, metavar="PORT",
                   help="a live view: a Foxglove WebSocket server on ws://HOST:PORT (default "
                        f"{DEFAULT_PORT}; 0: any free port) with the flight log's topics, "
                        "while it flies (docs/live.md)")
    p.add_argument("--live-host", default=DEFAULT_HOST, metavar="HOST",
                   help=f"the address --live serves on (default {DEFAULT_HOST}, this machine "
                        "only; 0.0.0.0: every interface)")
    # the socketpair end a `run --live` in the host's namespace passes down (internal)
    p.add_argument("--live-fd", type=int, default=None, help=argparse.SUPPRESS)


def _live_sink(args):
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


def _add_gcs_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--gcs", nargs="?", const=GCS_DEFAULT_PORT, type=_port_number,
                   metavar="PORT",
                   help="a ground station on this machine: the simulator's MAVLink stream to "
                        f"127.0.0.1:PORT (default {GCS_DEFAULT_PORT}) and its requests back, "
                        "relayed out of the private network namespace when there is one "
                        "(docs/ground-station.md); [wire] gcs_port for `sim`")
    # the socketpair end a `run --gcs` in the host's namespace passes down (internal)
    p.add_argument("--gcs-fd", type=int, default=None, help=argparse.SUPPRESS)


