"""Command line: `quadarm-sitl run ...`."""

from __future__ import annotations

import argparse
import sys

from quadarm_sim.tomlcheck import ConfigError

from .config import load_run_config
from .summary_io import format_summary, write_summary

EXIT_DIVERGED = 1
EXIT_CONFIG = 2


def _progress(total_s: float, enabled: bool):
    from tqdm import tqdm
    return tqdm(total=round(total_s, 2), unit="sim s", disable=not enabled,
                bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]")


def cmd_run(args) -> int:
    try:
        cfg = load_run_config(args.config, overrides={
            "gains": args.gains, "conditions": args.conditions, "seed": args.seed})
    except ConfigError as exc:
        print(f"quadarm-sitl: configuration error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    from .inproc import run_inproc
    dt = 1.0 / cfg.conditions.control_rate_hz
    every = max(1, round(0.5 / dt))
    with _progress(cfg.scenario.duration_s, not args.quiet and sys.stderr.isatty()) as bar:
        def on_tick(k: int, n: int) -> None:
            if (k + 1) % every == 0 or k + 1 == n:
                bar.n = round((k + 1) * dt, 2)
                bar.refresh()
        summary = run_inproc(cfg, on_tick=on_tick)
    print(format_summary(summary))
    if args.summary:
        write_summary(summary, args.summary)
        print(f"  summary written to {args.summary}")
    return 0 if summary["stable"] else EXIT_DIVERGED


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="quadarm-sitl", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="fly the scenario and print a summary")
    run.add_argument("--transport", choices=["inproc"], default="inproc",
                     help="inproc: plant and controller in one process")
    run.add_argument("--config", help="run configuration TOML (default: the packaged run.toml)")
    run.add_argument("--conditions", help="paper | ideal (or a name in the conditions file)")
    run.add_argument("--gains", help="default | table2 (or a profile in the gains file)")
    run.add_argument("--seed", type=int, help="random seed of the sensor noise")
    run.add_argument("--summary", help="write the summary JSON here")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=cmd_run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
