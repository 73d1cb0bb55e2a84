"""Which controller flies: the paper's (the default), or a user's class named on the command
line as `--controller MODULE:CLASS` or `--controller path/to/file.py:CLASS`.

Either is built through the contract (quadarm_iface.controller): `Class(vehicle, rates,
reference)`. The paper's controller also takes the run's gain profile and model error.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import sys
from pathlib import Path

from quadarm_iface.controller import Rates
from quadarm_sim.tomlcheck import ConfigError

from quadarm_sitl.config import RunConfig
from quadarm_sitl.flight.inputs import reference_for

PAPER = "paper"


def rates_of(cfg: RunConfig) -> Rates:
    c = cfg.conditions
    return Rates(control_hz=c.control_rate_hz, pose_hz=c.pose_rate_hz, joint_hz=c.joint_rate_hz)


def load_controller_class(spec: str):
    """The class `spec` names ("MODULE:CLASS" or "path/to/file.py:CLASS"); ConfigError
    (naming --controller) when it cannot be found or is not a controller."""
    where, sep, name = spec.rpartition(":")
    if not sep or not where or not name:
        raise ConfigError(f"--controller {spec!r}: expected MODULE:CLASS or path/to/file.py:CLASS")
    try:
        if where.endswith(".py"):
            path = Path(where)
            if not path.is_file():
                raise ConfigError(f"--controller {spec!r}: {where}: no such file")
            module_name = f"quadarm_user_controller_{path.stem}"
            loader_spec = importlib.util.spec_from_file_location(module_name, path)
            module = importlib.util.module_from_spec(loader_spec)
            sys.modules[module_name] = module
            loader_spec.loader.exec_module(module)
        else:
            module = importlib.import_module(where)
    except ConfigError:
        raise
    except Exception as exc:       # noqa: BLE001 - the user's module failed to import
        raise ConfigError(f"--controller {spec!r}: cannot import {where}: "
                          f"{type(exc).__name__}: {exc}") from None
    cls = getattr(module, name, None)
    if cls is None:
        raise ConfigError(f"--controller {spec!r}: {where} has no {name}")
    if not inspect.isclass(cls) or not callable(getattr(cls, "step", None)):
        raise ConfigError(f"--controller {spec!r}: {name} is not a class with a "
                          "step(t_s, measurements) method")
    return cls


def build_controller(cfg: RunConfig, spec: str | None = None, reference=None):
    """The controller of the run: `spec` None or "paper" for the paper's; `reference`: the
    run's desired EE trajectory when the caller has it (default: built here)."""
    rates = rates_of(cfg)
    reference = reference_for(cfg) if reference is None else reference
    if spec in (None, PAPER):
        from quadarm_sitl.controller import PaperController
        return PaperController(cfg.vehicle, rates, reference, gains=cfg.gains,
                               inertia_scale=cfg.conditions.inertia_scale,
                               scale_gravity=cfg.conditions.scale_gravity)
    cls = load_controller_class(spec)
    try:
        return cls(cfg.vehicle, rates, reference)
    except Exception as exc:       # noqa: BLE001 - the user's constructor failed
        raise ConfigError(f"--controller {spec!r}: {cls.__name__}(vehicle, rates, reference) "
                          f"failed: {type(exc).__name__}: {exc}") from None
