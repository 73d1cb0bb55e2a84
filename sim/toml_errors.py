"""What a TOML syntax error says, in the file's terms: tomllib names a key given twice by
its line and column alone ("Cannot overwrite a value (at line 4, column 13)"); this finds
the statement on that line and names its key ("line 4: wire.sim_port is given twice").
Any other error keeps tomllib's words, with its keys written as the file writes them."""

from __future__ import annotations

import re
import tomllib
from typing import Any

_WHERE = re.compile(r"^(?P<what>.*) \(at line (?P<line>\d+), column \d+\)$")
_TUPLE_KEY = re.compile(r"\((?:'[^']*'(?:, )?)+,?\)")          # ('wire', 'sim_port')
_HEADER = re.compile(r"^\s*\[\[?(?P<key>[^\[\]]+)\]\]?\s*(?:#.*)?$")
_KEY_VALUE = re.compile(r"^\s*(?P<key>[^=#\[\]]+?)\s*=")
# tomllib's errors about a key the file gives where it already has one
_GIVEN_AGAIN = ("Cannot overwrite a value", "Cannot declare", "Cannot redefine namespace",
                "Cannot mutate immutable namespace", "Duplicate inline table key")


def decode_error_message(text: str, exc: tomllib.TOMLDecodeError) -> str:
    """The one-line message for `exc`, raised parsing `text`."""
    message = _TUPLE_KEY.sub(lambda m: _dotted(_tuple_key_parts(m.group())), str(exc))
    where = _WHERE.match(message)
    if where is None or not where["what"].startswith(_GIVEN_AGAIN):
        return message
    line = int(where["line"])
    said = _key_given_again(text.splitlines(), line, where["what"])
    return f"line {line}: {said}" if said else message


def _key_given_again(lines: list[str], line: int, what: str) -> str | None:
    """What the statement that ends on `line` does wrong, naming its key; None when the
    statement cannot be found (the error's own words are kept then)."""
    found = _statement(lines, line)
    if found is None:
        return None
    start, is_header, key = found
    full = key if is_header else _table_above(lines, start) + key
    name = f"[{_dotted(full)}]" if is_header else _dotted(full)
    if what.startswith("Duplicate inline table key"):
        return f"{name}: its inline table gives {what.split()[-1]} twice"
    if what.startswith("Cannot mutate immutable namespace"):
        return (f"{name}: {what.split()[-1]} is an inline table or array, complete where "
                "it is written")
    if what.startswith("Cannot redefine namespace"):
        return f"{name}: [{what.split()[-1]}] is a table of its own: set the key there"
    node: Any = _parsed(lines[:start - 1])
    for i, part in enumerate(full):
        if isinstance(node, list):
            node = node[-1]                       # [[...]]: the last table of the array
        if not isinstance(node, dict):
            return f"{name}: {_dotted(full[:i])} is a value, not a table"
        if part not in node:
            return None
        node = node[part]
    if is_header and isinstance(node, list):
        return f"{name}: {_dotted(full)} is an array of tables ([{name}])"
    if is_header and not isinstance(node, dict):
        return f"{name}: {_dotted(full)} is a value, not a table"
    return f"{name} is given twice"


def _statement(lines: list[str], line: int) -> tuple[int, bool, tuple[str, ...]] | None:
    """(its first line, whether it is a table header, its key) of the statement that ends
    on `line` (a value can span lines: an array's rows)."""
    for n in range(line, 0, -1):
        found = _starts_statement(lines, n)
        if found is not None:
            return n, *found
    return None


def _table_above(lines: list[str], line: int) -> tuple[str, ...]:
    """The key of the table header above `line` (none: the root table)."""
    for n in range(line - 1, 0, -1):
        found = _starts_statement(lines, n)
        if found is not None and found[0]:
            return found[1]
    return ()


def _starts_statement(lines: list[str], n: int) -> tuple[bool, tuple[str, ...]] | None:
    """(whether it is a table header, its key) if line `n` starts a statement: it reads
    as a header or a key/value pair, and the file up to it parses (a row of a multi-line
    array, "[3]", reads as a header, but the array before it is not closed)."""
    text = lines[n - 1]
    header = _HEADER.match(text)
    pair = None if header else _KEY_VALUE.match(text)
    key = _parse_key((header or pair)["key"]) if header or pair else None
    if key is None or _parsed(lines[:n - 1]) is None:
        return None
    return header is not None, key


def _parsed(lines: list[str]) -> dict | None:
    try:
        return tomllib.loads("\n".join(lines))
    except tomllib.TOMLDecodeError:
        return None


def _parse_key(text: str) -> tuple[str, ...] | None:
    """A TOML key as written (dotted, quoted parts allowed) as its parts; None if `text`
    is not a key."""
    try:
        node = tomllib.loads(f"{text} = 0")
    except tomllib.TOMLDecodeError:
        return None
    parts = []
    while isinstance(node, dict):
        (part, node), = node.items()
        parts.append(part)
    return tuple(parts)


def _tuple_key_parts(text: str) -> tuple[str, ...]:
    """tomllib's repr of a key, "('wire', 'sim_port')", as its parts."""
    return tuple(re.findall(r"'([^']*)'", text))


def _dotted(parts: tuple[str, ...]) -> str:
    """A key's parts as the file writes them: bare where they can be, else quoted."""
    return ".".join(p if re.fullmatch(r"[A-Za-z0-9_-]+", p) else f'"{p}"' for p in parts)
