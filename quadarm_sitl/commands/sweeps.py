"""`quadarm-sitl sweep SWEEP.toml --out DIR` and `quadarm-sitl tune TUNE.toml --out DIR`:
many flights on Ray (quadarm_sitl.sweeps; docs/sweeps.md)."""

from __future__ import annotations

import sys
from pathlib import Path

from quadarm_sim.tomlcheck import ConfigError

from quadarm_sitl.commands.loading import say_config_error
from quadarm_sitl.commands.signals import stop_signals_interrupt
from quadarm_sitl.exits import EXIT_CONFIG, EXIT_INTERRUPTED, raise_if_stopped


def add_parsers(sub) -> None:
    p = sub.add_parser("sweep", help="fly the flights of a sweep file on Ray, a table and a "
                                     "report at the end (docs/sweeps.md)")
    p.add_argument("sweep", help="the sweep file (TOML)")
    p.add_argument("--out", required=True, help="results folder; a rerun into it skips the "
                                                "flights that have finished")
    _add_engine_options(p)
    p.set_defaults(func=cmd_sweep)
    t = sub.add_parser("tune", help="search gains with Optuna, trials flown on Ray "
                                    "(docs/sweeps.md)")
    t.add_argument("tune", help="the tune file (TOML)")
    t.add_argument("--out", required=True, help="results folder (the study is resumed from "
                                                "its study.db)")
    _add_engine_options(t)
    t.set_defaults(func=cmd_tune)


def _add_engine_options(p) -> None:
    p.add_argument("--address", help="a Ray cluster to run on: HEAD:6379 from a machine "
                                     "with a node of it (as `ray start --head` prints), or "
                                     "ray://HEAD:10001 (Ray Client) from any machine; "
                                     "default: a local Ray instance with this machine's CPUs")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _load(load, path):
    """The sweep or tune file, or None after a one-line configuration error."""
    try:
        return load(path)
    except ConfigError as exc:
        say_config_error(exc)
        return None


_held_locks = []        # the output folder's lock, held until this process ends


def _out(path: str) -> Path | None:
    """The output folder, made and locked for this process (two sweeps or tunes writing
    one folder would mark each other's work failed); None after a one-line error when
    another process holds it."""
    import fcntl
    import os
    out = Path(path)
    out.mkdir(parents=True, exist_ok=True)
    lock = open(out / ".lock", "a+")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        lock.seek(0)
        holder = lock.read().strip() or "another process"
        lock.close()
        say_config_error(f"--out {path}: in use by {holder}, a sweep or tune writing there; "
                      "wait for it to end, or use another folder")
        return None
    lock.seek(0)
    lock.truncate()
    lock.write(f"pid {os.getpid()}\n")
    lock.flush()
    _held_locks.append(lock)
    return out


def cmd_sweep(args) -> int:
    from quadarm_sitl.sweeps.engine import ClusterRefused, finished, run_flights
    from quadarm_sitl.sweeps.report import outcome_line, write_report
    from quadarm_sitl.sweeps.results import rows, write_tables
    from quadarm_sitl.sweeps.spec import load_sweep
    sweep = _load(load_sweep, args.sweep)
    if sweep is None:
        return EXIT_CONFIG
    out = _out(args.out)
    if out is None:
        return EXIT_CONFIG
    flights = sweep.flights()
    print(f"quadarm-sitl sweep {sweep.name}: {len(flights)} flights ({sweep.transport}"
          f"{', ' + sweep.mode if sweep.transport == 'wire' else ''}) into {out}",
          file=sys.stderr)
    stop_signals_interrupt()
    interrupted = False
    try:
        summaries = run_flights(flights, out, args.address, progress=not args.quiet)
    except ClusterRefused as exc:
        say_config_error(exc)
        return EXIT_CONFIG
    except KeyboardInterrupt:
        interrupted = True
        summaries = {f.id: s for f in flights if (s := finished(out, f)) is not None}
    table = rows(flights, summaries)
    parquet, csv_path = write_tables(table, out)
    report = write_report(sweep, table, out, len(flights))
    print(outcome_line(table, len(flights)))
    print(f"  table: {parquet}, {csv_path}\n  report: {report}")
    if interrupted:
        print(f"  interrupted: rerun the same command to fly the other "
              f"{len(flights) - len(table)}", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


def cmd_tune(args) -> int:
    from quadarm_sitl.sweeps.engine import ClusterRefused
    from quadarm_sitl.sweeps.tune import load_tune, tune_and_report
    tune = _load(load_tune, args.tune)
    if tune is None:
        return EXIT_CONFIG
    out = _out(args.out)
    if out is None:
        return EXIT_CONFIG
    at_once = "as many as the CPUs fly" if tune.parallel is None else tune.parallel
    print(f"quadarm-sitl tune {tune.name}: {tune.trials} trials of {len(tune.seeds)} flights, "
          f"{at_once} at once, into {out}", file=sys.stderr)
    stop_signals_interrupt()
    try:
        result = tune_and_report(tune, out, args.address, progress=not args.quiet)
        raise_if_stopped()           # a stop that came as it ended, its raise lost
    except (ConfigError, ClusterRefused) as exc:
        say_config_error(exc)
        return EXIT_CONFIG
    except KeyboardInterrupt:
        print("  interrupted: the study is kept in study.db; rerun to go on", file=sys.stderr)
        return EXIT_INTERRUPTED
    if result is None:
        print("no trial completed", file=sys.stderr)
        return 1
    study, gains_path, report = result
    print(f"best trial {study.best_trial.number}: score {study.best_value:.3f}; "
          f"gains {gains_path}; report {report}")
    return 0
