"""Which controller flies (the run's provenance): `controller = "paper"` in the run file,
or `--controller`; a user's class named as MODULE:CLASS or path/to/file.py:CLASS, recorded
with the SHA-256 of the file that defines it and, for a file, of the user's modules it
imports from its folder (the summary's and the log's `config`)."""

from __future__ import annotations

import hashlib
import importlib.util
from dataclasses import dataclass
from modulefinder import ModuleFinder
from pathlib import Path

from quadarm_sitl.code_version import PACKAGES

PAPER = "paper"


@dataclass(frozen=True)
class UserModule:
    """A module of the user's that a controller file imports from its own folder."""
    name: str                  # as imported ("mylib", "pkg.part")
    file: str
    sha256: str


@dataclass(frozen=True)
class ControllerRef:
    spec: str                  # "paper", "MODULE:CLASS" or "path/to/file.py:CLASS"
    file: str | None = None    # the file that defines it (None for the paper's: the package's)
    sha256: str | None = None  # of that file, when it could be read
    modules: tuple[UserModule, ...] = ()   # a file's modules beside it (folder_modules)
    # (how a banner or a report names it, from a summary's config: flight.summary.flown_by)


def _sha256(file: Path) -> str:
    return hashlib.sha256(file.read_bytes()).hexdigest()


def folder_modules(file: Path) -> tuple[UserModule, ...]:
    """The user's modules that the controller file `file` imports from its folder, and
    those import in turn, found as Python finds them with that folder first on the
    import path (flight.controllers puts it there): read from the code, not run, so an
    import inside a function counts and one made by name at run time (importlib) does
    not. Our own packages are left out (the summary's `code` covers them). A file that
    cannot be read through is left to the controller's loading, which says why."""
    folder = file.resolve().parent
    finder = ModuleFinder(path=[str(folder)], excludes=list(PACKAGES))
    try:
        finder.run_script(str(file))
    except (OSError, SyntaxError, ValueError):
        pass
    found = (UserModule(name, m.__file__, _sha256(Path(m.__file__)))
             for name, m in finder.modules.items()
             if name != "__main__" and m.__file__ and Path(m.__file__).is_file())
    return tuple(sorted(found, key=lambda m: m.name))


def controller_ref(spec: str, base: Path | None) -> ControllerRef:
    """The controller `spec` names; a relative file is relative to `base` (the run file's
    folder; the command line makes its own absolute). What cannot be found is left to
    the controller's loading, which says so naming --controller."""
    if spec == PAPER:
        return ControllerRef(PAPER)
    where, sep, name = spec.rpartition(":")
    if where.endswith(".py"):
        path = Path(where)
        if base is not None and not path.is_absolute():
            path = base / path
            spec = f"{path}:{name}"
        file = path
    else:
        try:
            found = importlib.util.find_spec(where) if sep and where else None
        except (ImportError, ValueError):
            found = None
        file = Path(found.origin) if found is not None and found.origin else None
    if file is None or not file.is_file():
        return ControllerRef(spec)
    modules = folder_modules(file) if where.endswith(".py") else ()
    return ControllerRef(spec, str(file), _sha256(file), modules)
