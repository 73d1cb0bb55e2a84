"""Which code flies: the package's version and a SHA-256 of its sources (the three
packages' modules and data files, as installed or checked out), computed once a process.
Every summary carries it (`code`), every sweep flight's id is made with it, and a sweep
or tune refuses a cluster node whose code differs from the driver's."""

from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
from functools import lru_cache
from pathlib import Path

PACKAGES = ("quadarm_iface", "quadarm_sim", "quadarm_sitl")
SOURCE_SUFFIXES = (".py", ".toml", ".dbc", ".urdf", ".md")


def _files(package: str) -> list[tuple[str, Path]]:
    spec = importlib.util.find_spec(package)        # found, not imported (no Pinocchio)
    root = Path(next(iter(spec.submodule_search_locations)))
    return sorted((f"{package}/{p.relative_to(root).as_posix()}", p) for p in root.rglob("*")
                  if p.suffix in SOURCE_SUFFIXES and "__pycache__" not in p.parts
                  and p.is_file())


@lru_cache(maxsize=1)
def code_version() -> dict[str, str]:
    """{"version": the package's, "source_sha256": over every source file, by path}."""
    h = hashlib.sha256()
    for name, path in (f for package in PACKAGES for f in _files(package)):
        h.update(name.encode() + b"\0" + path.read_bytes() + b"\0")
    try:
        version = importlib.metadata.version("quadarm-sitl")
    except importlib.metadata.PackageNotFoundError:
        version = "not installed"
    return {"version": version, "source_sha256": h.hexdigest()}
