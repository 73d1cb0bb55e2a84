"""Which controller flies: the paper's (the default), or a user's class named on the command
line as `--controller MODULE:CLASS` or `--controller path/to/file.py:CLASS`.

Either is built through the contract (quadarm_iface.controller): `Class(vehicle, rates,
reference)`. The paper's controller also takes the run's gain profile and model error.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import os
import sys
import sysconfig
import traceback
from pathlib import Path
from typing import NamedTuple

from quadarm_iface.controller import InvalidCommands, Rates
from quadarm_sim.tomlcheck import ConfigError

from quadarm_sitl.config import RunConfig
from quadarm_sitl.config.controller import PAPER
from quadarm_sitl.flight.inputs import reference_for



def rates_of(cfg: RunConfig) -> Rates:
    c = cfg.conditions
    return Rates(control_hz=c.control_rate_hz, pose_hz=c.pose_rate_hz, joint_hz=c.joint_rate_hz)


def _first_on_import_path(folder: Path) -> None:
    """A controller file's folder first on the import path, as `python file.py` has its
    own, so that the modules beside it import, as it loads and as it flies: for the
    process's life (config.controller.folder_modules records them)."""
    entry = str(folder)
    if entry in sys.path:
        sys.path.remove(entry)
    sys.path.insert(0, entry)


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
            _first_on_import_path(path.resolve().parent)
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
    """The controller of the run: `spec` (default: the run's, `cfg.controller`) "paper" for
    the paper's; `reference`: the run's desired EE trajectory when the caller has it
    (default: built here)."""
    spec = cfg.controller.spec if spec is None else spec
    rates = rates_of(cfg)
    reference = reference_for(cfg) if reference is None else reference
    if spec in (None, PAPER):
        from quadarm_sitl.controller import PaperController
        payload = cfg.scenario.world.payload
        return PaperController(cfg.vehicle, rates, reference, gains=cfg.gains,
                               inertia_scale=cfg.conditions.inertia_scale,
                               scale_gravity=cfg.conditions.scale_gravity,
                               told_payload=payload if payload and payload.told else None)
    cls = load_controller_class(spec)
    try:
        return cls(cfg.vehicle, rates, reference)
    except Exception as exc:       # noqa: BLE001 - the user's constructor failed
        raise ConfigError(f"--controller {spec!r}: {cls.__name__}(vehicle, rates, reference) "
                          f"failed: {type(exc).__name__}: {exc}") from None


class ControllerFailure(NamedTuple):
    """Why a controller stopped flying: the one-line reason (the failsafe's, the summary's)
    and the full traceback (the flight log's, and stderr's with --debug)."""
    reason: str
    traceback: str


_LIBRARY_DIRS = tuple({os.path.realpath(sysconfig.get_paths()[key]) + os.sep
                       for key in ("stdlib", "platstdlib", "purelib", "platlib")})


def _shown(path: str) -> str:
    try:
        rel = os.path.relpath(path)
    except ValueError:             # another drive
        return path
    return path if rel.startswith("..") else rel


def invalid_commands(detail: str, traceback_text: str) -> ControllerFailure:
    """The failure of an answer that is no valid commands (`detail` names the field), on
    every path: in process, in the controller process, at the simulator's receive."""
    return ControllerFailure(f"the controller's commands are invalid: {detail}", traceback_text)


def failure_of(exc: BaseException) -> ControllerFailure:
    """The failure a step's exception or invalid answer (`InvalidCommands`) is: the reason
    names the exception and the place it was raised in the controller's code (the deepest
    frame outside Python's library and the installed packages; the deepest of all when
    every frame is in them, as for the paper's controller in a wheel)."""
    text = "".join(traceback.format_exception(exc))
    if isinstance(exc, InvalidCommands):
        return invalid_commands(str(exc), text)
    frames = traceback.extract_tb(exc.__traceback__)
    own = [f for f in frames if not os.path.realpath(f.filename).startswith(_LIBRARY_DIRS)]
    where = (own or frames)[-1] if frames else None
    at = f" ({_shown(where.filename)}:{where.lineno}, in {where.name})" if where else ""
    return ControllerFailure(f"the controller raised {type(exc).__name__}: {exc}{at}", text)
