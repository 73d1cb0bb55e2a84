"""The run options of `run`, `sim` and `controller` (one table, RUN_OPTIONS), how they are
added to a command's parser, and how `run --transport wire` passes them on to its child
processes; the ground station's and the live view's options of `run` and `sim`."""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass

from quadarm_sitl.config.faults import Faults

GCS_DEFAULT_PORT = 14550


def instance_number(text: str) -> int:
    """argparse type of --instance: a whole number, 0 or more."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"{n}: instances are numbered 0, 1, 2, ...")
    return n


def port_number(text: str) -> int:
    """argparse type of --gcs: a UDP port, 1 to 65535."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 1 <= n <= 65535:
        raise argparse.ArgumentTypeError(f"{n}: a port is 1 to 65535")
    return n


def live_port(text: str) -> int:
    """argparse type of --live: a TCP port, 0 (any free one, printed) to 65535."""
    return 0 if text == "0" else port_number(text)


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
    RunOption("--instance", dict(type=instance_number,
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


def add_run_options(p: argparse.ArgumentParser) -> None:
    """The run options; for `run` and `sim`, the ground station's and the live view's too."""
    for option in RUN_OPTIONS:
        _add_option(p, option)
    if p.prog.split()[-1] in ("run", "sim"):
        _add_gcs_options(p)
        _add_live_options(p)


def add_vehicle_option(p: argparse.ArgumentParser) -> None:
    _add_option(p, VEHICLE_OPTION)


def _add_live_options(p: argparse.ArgumentParser) -> None:
    from quadarm_sitl.flightlog.live import DEFAULT_HOST, DEFAULT_PORT
    p.add_argument("--live", nargs="?", const=DEFAULT_PORT, type=live_port, metavar="PORT",
                   help="a live view: a Foxglove WebSocket server on ws://HOST:PORT (default "
                        f"{DEFAULT_PORT}; 0: any free port) with the flight log's topics, "
                        "while it flies (docs/live.md)")
    p.add_argument("--live-host", default=DEFAULT_HOST, metavar="HOST",
                   help=f"the address --live serves on (default {DEFAULT_HOST}, this machine "
                        "only; 0.0.0.0: every interface)")
    # the socketpair end a `run --live` in the host's namespace passes down (internal)
    p.add_argument("--live-fd", type=int, default=None, help=argparse.SUPPRESS)


def _add_gcs_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--gcs", nargs="?", const=GCS_DEFAULT_PORT, type=port_number,
                   metavar="PORT",
                   help="a ground station on this machine: the simulator's MAVLink stream to "
                        f"127.0.0.1:PORT (default {GCS_DEFAULT_PORT}) and its requests back, "
                        "relayed out of the private network namespace when there is one "
                        "(docs/ground-station.md); [wire] gcs_port for `sim`")
    # the socketpair end a `run --gcs` in the host's namespace passes down (internal)
    p.add_argument("--gcs-fd", type=int, default=None, help=argparse.SUPPRESS)


def common_argv(args) -> list[str]:
    """The run options the command line gave, as both child processes take them."""
    return _child_argv(args, "both")


def controller_argv(args) -> list[str]:
    """The run options for the controller process alone (--debug)."""
    return _child_argv(args, "controller")


def _child_argv(args, to: str) -> list[str]:
    out = []
    for option in RUN_OPTIONS:
        if option.to == to:
            out += option.argv(getattr(args, option.dest, None))
    return out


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
