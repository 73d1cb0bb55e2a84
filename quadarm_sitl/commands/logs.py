"""`quadarm-sitl analyze`, `export` and `recover`: what is done with a flight log after
the flight. None of them loads Pinocchio."""

from __future__ import annotations

import sys

from quadarm_sitl.exits import EXIT_CONFIG
from quadarm_sitl.flight.summary import format_summary, format_verdict, write_summary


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
    from quadarm_sitl.analysis.internals_figures import internals_names, plot_internals
    from quadarm_sitl.analysis.plots import write_plots
    from quadarm_sitl.analysis.report import write_report
    names = internals_names(log)
    unknown = [n for n in args.plot_internals or [] if n not in names]
    if unknown:
        print(f"quadarm-sitl analyze: --plot-internals {' '.join(unknown)}: not in the log's "
              f"internals ({', '.join(names) or 'none logged'})", file=sys.stderr)
        return EXIT_CONFIG
    write_summary(summary, out / "summary.json")
    with _bar(args, "plots") as bar:
        plots = write_plots(log, out) + plot_internals(log, args.plot_internals or [], out)
        bar.update(1)
    report = write_report(log, summary, plots, out)
    if args.quiet:
        print(format_verdict(summary))
        return 0
    print(format_summary(summary))
    if names:
        print("  controller internals: " + ", ".join(
            n if size is None else f"{n} ({size})" for n, size in names.items())
            + ("" if args.plot_internals else " (plot them: --plot-internals NAME ...)"))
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


