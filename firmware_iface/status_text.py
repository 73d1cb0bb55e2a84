"""A controller's failure on the wire (SPEC.md, "When the controller fails"): MAVLink 2
STATUSTEXT, a text longer than one message split into chunks as the message defines it
(`id` names the text, `chunk_seq` counts from 0, a chunk of fewer than 50 bytes ends it).

The controller sends the traceback (severity MAV_SEVERITY_DEBUG) and then the one-line
reason (MAV_SEVERITY_CRITICAL); the simulator ends the flight through the failsafe with
that reason when the CRITICAL text is complete.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

CHUNK_BYTES = 50                     # STATUSTEXT.text
FAILURE_SEVERITY = mavlink2.MAV_SEVERITY_CRITICAL
TRACEBACK_SEVERITY = mavlink2.MAV_SEVERITY_DEBUG
FAILURE_TEXT_ID, TRACEBACK_TEXT_ID = 1, 2          # STATUSTEXT.id (the layout's: telemetry)
MAX_CHUNKS = 256                     # chunk_seq is a uint8: 12,800 bytes at most


def status_texts(text: str, severity: int, text_id: int) -> list:
    """STATUSTEXT messages carrying `text` (ASCII, other characters as Python escapes;
    cut at MAX_CHUNKS chunks)."""
    data = text.encode("ascii", "backslashreplace")[:CHUNK_BYTES * MAX_CHUNKS - 1]
    chunks = [data[i:i + CHUNK_BYTES] for i in range(0, len(data) + 1, CHUNK_BYTES)]
    return [mavlink2.MAVLink_statustext_message(severity, chunk, text_id, seq)
            for seq, chunk in enumerate(chunks)]


class StatusTextAssembler:
    """Puts chunked STATUSTEXTs together: `add` returns (severity, text) once a text is
    complete (its last chunk in, none missing), else None. A repeated text is given once."""

    def __init__(self):
        self._parts: dict[int, dict[int, bytes]] = {}
        self._done: set[int] = set()

    def add(self, m) -> tuple[int, str] | None:
        raw = m.text.encode("ascii", "replace") if isinstance(m.text, str) else bytes(m.text)
        raw = raw.split(b"\0", 1)[0]
        if m.id == 0:                  # a text of one message, unchunked
            return m.severity, raw.decode("ascii", "replace")
        if m.id in self._done:
            return None
        parts = self._parts.setdefault(m.id, {})
        parts[m.chunk_seq] = raw
        last = [seq for seq, chunk in parts.items() if len(chunk) < CHUNK_BYTES]
        if not last or any(seq not in parts for seq in range(min(last))):
            return None
        del self._parts[m.id]
        self._done.add(m.id)
        return m.severity, b"".join(parts[seq] for seq in range(min(last) + 1)).decode(
            "ascii", "replace")
