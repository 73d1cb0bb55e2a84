"""`quadarm-sitl conformance [options] -- COMMAND ...`: the protocol's cases against a
controller command (quadarm_sitl.conformance; docs/conformance.md)."""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

EXIT_FAILED = 1


def add_parser(sub) -> None:
    p = sub.add_parser("conformance", help="fly a controller command through the protocol's "
                                           "cases (SPEC.md) and judge each rule")
    p.add_argument("--mode", choices=["lockstep", "realtime", "all"], default="lockstep",
                   help="the cases to fly: the lockstep ones (default), the real-time one, "
                        "or both; `{mode}` in COMMAND becomes the case's mode")
    p.add_argument("--scenario", default="builtin:short_hop",
                   help="the simulator's scenario (the command must fly the same one); "
                        "default builtin:short_hop")
    p.add_argument("--no-telemetry", action="store_true",
                   help="the command sends no DEBUG_FLOAT_ARRAY: the simulator does not wait "
                        "for it")
    p.add_argument("--rule", action="append", metavar="NAME",
                   help="judge only this rule (repeatable; and what it needs)")
    p.add_argument("--discovery-timeout-s", type=_discovery_timeout, default=None,
                   metavar="S", help="how long the simulator of each case waits for the "
                                     "command's first HEARTBEAT before it starts anyway "
                                     "(default 10; at least 4, above the late start's 3 s)")
    p.add_argument("--json", metavar="PATH", help="write the table here as JSON")
    p.add_argument("--workdir", metavar="DIR",
                   help="keep each case's run file, summary and logs here (default: a "
                        "temporary folder, removed at the end)")
    p.add_argument("cmd", nargs="+", metavar="COMMAND",
                   help="the controller command, after `--`")
    p.set_defaults(func=cmd_conformance)


def _discovery_timeout(text: str) -> float:
    import argparse
    from quadarm_sitl.conformance.cases import LATE_START_S
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not LATE_START_S + 1.0 <= value <= 600.0:
        raise argparse.ArgumentTypeError(f"{value:g} s: must be {LATE_START_S + 1.0:g} to 600 s "
                                         f"(the late-start case starts the command "
                                         f"{LATE_START_S:g} s late)")
    return value


def cmd_conformance(args) -> int:
    from quadarm_sitl.conformance import RULES
    from quadarm_sitl.wire.pair import in_private_netns, reexec_in_netns
    command = list(args.cmd)
    if command and command[0] == "--":
        command = command[1:]
    if not command:
        print("quadarm-sitl conformance: no COMMAND given (quadarm-sitl conformance -- "
              "COMMAND ...)", file=sys.stderr)
        return 2
    unknown = [r for r in args.rule or [] if r not in {x.name for x in RULES}]
    if unknown:
        print(f"quadarm-sitl conformance: unknown rule {', '.join(unknown)}; known: "
              f"{', '.join(r.name for r in RULES)}", file=sys.stderr)
        return 2
    if shutil.which(command[0]) is None:
        print(f"quadarm-sitl conformance: cannot run {command[0]!r}: not found or not "
              "executable", file=sys.stderr)
        return 2
    if not in_private_netns():       # one namespace for all cases: each a fresh pair in it
        return reexec_in_netns(sys.argv[1:])
    import signal

    def interrupt(_signum, _frame):  # SIGTERM (passed on by the run outside): clean up
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, interrupt)
    from quadarm_sitl.conformance import run_conformance
    from quadarm_sitl.conformance.table import format_table, write_json
    rules = None
    if args.rule:
        rules = set(args.rule)
        needs = {r.name: r.needs for r in RULES}
        todo = list(rules)
        while todo:
            for n in needs[todo.pop()]:
                if n not in rules:
                    rules.add(n)
                    todo.append(n)
    keep = args.workdir is not None
    workdir = Path(args.workdir) if keep else Path(tempfile.mkdtemp(prefix="quadarm-conformance-"))
    workdir.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()

    def on_case(case):
        print(f"  case {case.name} ({case.mode}) ...", file=sys.stderr, flush=True)
    try:
        from quadarm_sitl.conformance.runner import DISCOVERY_TIMEOUT_S
        rows = run_conformance(command, workdir, args.scenario, not args.no_telemetry,
                               args.mode, rules, on_case,
                               args.discovery_timeout_s or DISCOVERY_TIMEOUT_S)
    except KeyboardInterrupt:
        print("quadarm-sitl conformance: interrupted (the case's processes were ended)",
              file=sys.stderr)
        return 130
    finally:
        if not keep:
            shutil.rmtree(workdir, ignore_errors=True)
    if not keep:
        for r in rows:
            r.pop("command_log", None)
    print(format_table(rows, command))
    print(f"  {time.monotonic() - started:.1f} s")
    if args.json:
        write_json(rows, command, args.json)
        print(f"  table written to {args.json}")
    return EXIT_FAILED if any(r["result"] == "FAIL" for r in rows) else 0
