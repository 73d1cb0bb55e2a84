"""What a flight command shows and returns: the progress bar while it flies, the summary
(file and print) at its end, its exit status, and the controller's failure on stderr."""

from __future__ import annotations

import sys

from quadarm_sitl.exits import (EXIT_CONTROLLER_FAILED, EXIT_DIVERGED, EXIT_INTERRUPTED,
                                EXIT_UNSETTLED)
from quadarm_sitl.flight.summary import format_summary, format_verdict, write_summary


def progress_bar(total_s: float, enabled: bool):
    from tqdm import tqdm
    return tqdm(total=round(total_s, 2), unit="sim s", disable=not enabled,
                bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]")


def end_of_run(summary: dict, args, logged: bool) -> int:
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
