"""Loading what a command flies: the run configuration with the command line's options
applied, and the controller; a configuration error is one line on stderr."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

from quadarm_sim.tomlcheck import ConfigError

from quadarm_sitl.config import check_instance, load_run_config
from quadarm_sitl.config.faults import parse_fault_options
from quadarm_sitl.config.files import VEHICLES


def say_config_error(message) -> None:
    print(f"quadarm-sitl: configuration error: {message}", file=sys.stderr)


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


def load_run(args):
    """The run configuration of the command line, or None after a one-line error."""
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
        say_config_error(exc)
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


def wire_and_interface(cfg):
    """The wire that flies (cfg.wire, the command line applied by load_run) and the joint
    bus's interface resolved."""
    from quadarm_sitl.wire.links import resolve_can_interface
    return cfg.wire, resolve_can_interface(cfg.wire)


def load_controller(cfg, reference=None):
    """The controller --controller names (default: the paper's), or None after a
    one-line error."""
    from quadarm_sitl.flight.controllers import build_controller
    try:
        return build_controller(cfg, reference=reference)
    except ConfigError as exc:
        say_config_error(exc)
        return None
