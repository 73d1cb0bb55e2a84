"""Checked reading of TOML tables: every error names the field and the allowed range.

A `Table` wraps one parsed TOML table with its dotted path (e.g. ``vehicle.rotors``).
Each getter checks type and range and records the key as used; `done()` rejects keys
that nobody asked for, so a misspelt field stops the run instead of being ignored.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from contextlib import contextmanager
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

from .toml_errors import decode_error_message


class ConfigError(ValueError):
    """Bad configuration: the message names the field and what is allowed, and the source
    it comes from (a file, or the command line) once that is known (`source`)."""

    def __init__(self, message: str, source: str | None = None):
        super().__init__(message)
        self.source = source


@contextmanager
def errors_name_source(source: str):
    """A ConfigError raised inside gets `source` (a file name) in front of its message,
    unless it already names one (an error from a file read inside, for instance)."""
    try:
        yield
    except ConfigError as exc:
        if exc.source is not None:
            raise
        raise ConfigError(f"{source}: {exc}", source) from None


def load_toml(path: str | Path | Traversable) -> dict[str, Any]:
    if isinstance(path, str):
        path = Path(path)
    try:
        with path.open("rb") as f:
            text = f.read().decode()
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found", str(path)) from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, not a TOML file", str(path)) from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot be read ({exc.strerror})", str(path)) from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: not UTF-8 text (byte "
                          f"0x{exc.object[exc.start]:02x} at offset {exc.start})",
                          str(path)) from None
    return parse_toml(text, str(path))


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """The TOML `text` of the file `source` (as an error names it)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {decode_error_message(text, exc)}",
                          source) from None


def shown(value: Any) -> str:
    """A value as a message shows it: plain numbers, lists and strings as the file has them
    (a numpy number or array, or a tuple, shown as the float or list it stands for)."""
    return repr(_plain(value))


def _plain(value: Any) -> Any:
    if hasattr(value, "tolist"):                 # a numpy array or scalar
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


class Table:
    def __init__(self, data: dict[str, Any], path: str):
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: must be a table, got {type(data).__name__}")
        self._data = data
        self.path = path
        self._used: set[str] = set()
        self._known: set[str] = set()      # the keys asked about: what a misspelt one meant

    def _name(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def has(self, key: str) -> bool:
        """Is the optional `key` given? (A key of the format: `done()` names it for a
        misspelt one.)"""
        self._known.add(key)
        return key in self._data

    def _get(self, key: str, default: Any) -> Any:
        self._used.add(key)
        self._known.add(key)
        if key in self._data:
            return self._data[key]
        if default is _REQUIRED:
            raise ConfigError(f"{self._name(key)}: missing (required){self._misspelt(key)}")
        return default

    def _misspelt(self, key: str) -> str:
        """For a missing key: the key nobody has asked for yet that looks most like it (a
        typo'd `duraton_s` is named, not only the `duration_s` it hides). Only the nearest:
        the others may be fields still to be read."""
        near = nearest(key, [k for k in self._data if k not in self._used])
        return f"; the file has {self._name(near)}: misspelt?" if near else ""

    def raw(self, key: str, default: Any = None) -> Any:
        """The key's value as parsed (any type), for a caller that checks it itself."""
        return self._get(key, default)

    def contents(self) -> dict[str, Any]:
        """The whole table as parsed, every key taken (the caller checks them itself)."""
        self._used.update(self._data)
        return dict(self._data)

    def table(self, key: str, default: dict | None | object = None) -> "Table":
        value = self._get(key, {} if default is None else default)
        return Table(value, self._name(key))

    def keys(self) -> list[str]:
        return list(self._data)

    def number(self, key: str, default: Any = None, *, lo: float = -math.inf,
               hi: float = math.inf, lo_open: bool = False) -> float:
        value = self._get(key, _REQUIRED if default is None else default)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{self._name(key)}: must be a number, got {shown(value)}")
        number = float(value)
        bad_lo = number <= lo if lo_open else number < lo
        if not math.isfinite(number) or bad_lo or number > hi:
            raise ConfigError(f"{self._name(key)}: {shown(value)} out of range "
                              f"{'(' if lo_open else '['}{lo}, {hi}]")
        return number

    def integer(self, key: str, default: Any = None, *, lo: int = -(2**63),
                hi: int = 2**63 - 1) -> int:
        value = self._get(key, _REQUIRED if default is None else default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{self._name(key)}: must be an integer, got {shown(value)}")
        if not lo <= value <= hi:
            raise ConfigError(f"{self._name(key)}: {shown(value)} out of range [{lo}, {hi}]")
        return value

    def boolean(self, key: str, default: Any = None) -> bool:
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, bool):
            raise ConfigError(f"{self._name(key)}: must be true or false, got {shown(value)}")
        return value

    def string(self, key: str, default: Any = None, *, choices: tuple[str, ...] = ()) -> str:
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, str):
            raise ConfigError(f"{self._name(key)}: must be a string, got {shown(value)}")
        if choices and value not in choices:
            raise ConfigError(f"{self._name(key)}: {value!r} is not one of {', '.join(choices)}")
        return value

    def vector(self, key: str, n: int, default: Any = None, *, lo: float = -math.inf,
               hi: float = math.inf) -> tuple[float, ...]:
        value = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(value, (list, tuple)) or len(value) != n:
            raise ConfigError(f"{self._name(key)}: must be a list of {n} numbers, "
                              f"got {shown(value)}")
        out = []
        for i, v in enumerate(value):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or not lo <= v <= hi:
                raise ConfigError(f"{self._name(key)}[{i}]: {shown(v)} must be a number in "
                                  f"[{lo}, {hi}]")
            out.append(float(v))
        return tuple(out)

    def matrix(self, key: str, rows: int, cols: int) -> tuple[tuple[float, ...], ...]:
        value = self._get(key, _REQUIRED)
        if not isinstance(value, list) or len(value) != rows:
            raise ConfigError(f"{self._name(key)}: must be {rows} rows of {cols} numbers")
        sub = Table({str(i): row for i, row in enumerate(value)}, self._name(key))
        return tuple(sub.vector(str(i), cols) for i in range(rows))

    def done(self) -> None:
        unknown = sorted(set(self._data) - self._used)
        if unknown:
            known, prefix = sorted(self._known), f"{self.path}." if self.path else ""
            named = ", ".join(self._name(k) + did_you_mean(k, known, prefix) for k in unknown)
            raise ConfigError(f"{self.path or 'config'}: unknown field(s) {named}")


def nearest(word: str, known) -> str | None:
    """The known name a misspelt `word` most looks like, or None."""
    near = difflib.get_close_matches(word, list(known), n=1, cutoff=0.6)
    return near[0] if near else None


def did_you_mean(word: str, known, prefix: str = "") -> str:
    """" (did you mean NAME?)" for the known name a misspelt `word` most looks like, else
    ""; NAME is named with `prefix` (a table's path and a dot, say)."""
    near = nearest(word, known)
    return f" (did you mean {prefix}{near}?)" if near else ""


_REQUIRED = object()
REQUIRED = _REQUIRED               # `Table.raw(key, REQUIRED)`: a missing key is an error
