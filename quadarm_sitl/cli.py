"""Command line: `quadarm-sitl run | sim | controller | analyze | export | recover | bench |
conformance | scenarios | sweep | tune`
(the commands themselves: quadarm_sitl.commands)."""

from __future__ import annotations

import argparse
import logging
import os
import sys

from quadarm_sitl.commands import conformance, scenarios, sweeps
from quadarm_sitl.commands.flight import cmd_controller, cmd_run, cmd_sim
from quadarm_sitl.commands.logs import cmd_analyze, cmd_export, cmd_recover
from quadarm_sitl.commands.options import add_run_options, add_vehicle_option
from quadarm_sitl.exits import EXIT_BROKEN_PIPE


QUIET_HELP = ("no progress bar, and on stdout the verdict line alone (the flight, STABLE, "
              "SETTLED / NOT SETTLED, DIVERGED, ...: the exit status says it too); errors "
              "and warnings still on stderr, the files asked for still written")


def cmd_bench(args) -> int:
    from pathlib import Path

    from quadarm_sitl.bench.markdown import markdown
    from quadarm_sitl.bench.suite import run_bench
    result = run_bench(Path(args.out), args.quick, args.repeats, args.controller,
                       vehicle=args.vehicle)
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
    add_run_options(run)
    run.add_argument("--summary", help="write the summary JSON here")
    run.add_argument("--trace", help="write the true EE trajectory here (.npz)")
    run.add_argument("--log", default=None,
                     help="flight log (MCAP); default runs/<date>-<time>.mcap")
    run.add_argument("--no-log", action="store_true", help="do not record the flight")
    run.add_argument("--quiet", action="store_true", help=QUIET_HELP)
    run.set_defaults(func=cmd_run, argv=None)
    sim = sub.add_parser("sim", help="the simulator process (plant and sensors)")
    add_run_options(sim)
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
    add_run_options(ctl)
    ctl.add_argument("--report", help="write the controller's report JSON here")
    ctl.set_defaults(func=cmd_controller)
    an = sub.add_parser("analyze", help="metrics, plots and a report from a flight log alone")
    an.add_argument("log", help="the flight log (.mcap)")
    an.add_argument("--out", help="output folder (default: the log's name without .mcap)")
    an.add_argument("--quiet", action="store_true", help=QUIET_HELP)
    an.add_argument("--plot-internals", nargs="+", metavar="NAME",
                    help="plot these of the controller's internals (analyze lists the names)")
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
    be.add_argument("--controller", metavar="MODULE:CLASS",
                    help="bench this controller (docs/controllers.md) instead of the paper's")
    add_vehicle_option(be)
    be.set_defaults(func=cmd_bench)
    conformance.add_parser(sub)
    scenarios.add_parser(sub)
    sweeps.add_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # the modules' loggers (what they fall back to, and why) on stderr: warnings always,
    # the details with --debug
    logging.basicConfig(level=logging.DEBUG if getattr(args, "debug", False) else logging.WARNING,
                        format="quadarm-sitl: %(name)s: %(message)s", stream=sys.stderr)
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
