"""Which controller flies (the run's provenance): `controller = "paper"` in the run file,
or `--controller`; a user's class named as MODULE:CLASS or path/to/file.py:CLASS, recorded
with the SHA-256 of the file that defines it (the summary's and the log's `config`)."""

from __future__ import annotations

import hashlib
import importlib.util
from dataclasses import dataclass
from pathlib import Path

PAPER = "paper"


@dataclass(frozen=True)
class ControllerRef:
    spec: str                  # "paper", "MODULE:CLASS" or "path/to/file.py:CLASS"
    file: str | None = None    # the file that defines it (None for the paper's: the package's)
    sha256: str | None = None  # of that file, when it could be read
    # (how a banner or a report names it, from a summary's config: flight.summary.flown_by)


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
    return ControllerRef(spec, str(file), hashlib.sha256(file.read_bytes()).hexdigest())
