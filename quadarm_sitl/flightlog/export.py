"""Exports of a flight log to the field's formats.

- MAVLink traffic (both directions, in sim-time order) to a `.tlog`: each record a
  big-endian uint64 of microseconds since the epoch, then the raw MAVLink frame, as
  MAVProxy writes it (read by pymavlink's mavlogdump, MAVExplorer, UAV Log Viewer);
- joint-bus frames through python-can's own writers: candump `.log`, `.blf`, `.asc`
  (chosen by the extension, as `can.Logger` does).
Timestamps are the run's start (wall clock, from the log's metadata) plus the sim time, so
relative times are the sim's exactly. Missing folders of an output path are created (as
`run --log` does); an output that still cannot be written raises `ExportError`.
"""

from __future__ import annotations

import struct
from pathlib import Path

import can

from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.flightlog.reader import FlightLog

CAN_FORMATS = (".log", ".blf", ".asc")        # candump, Vector BLF, Vector ASC


class ExportError(ValueError):
    """The log cannot be exported, or an output cannot be written (the message says which)."""


def check_exportable(log: FlightLog) -> None:
    if "run" not in log.metadata:
        raise ExportError(f"{log.path}: no run metadata (not a quadarm-sitl log, or cut "
                          "before its first records)")


def _make_folders(path: Path) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExportError(f"{path}: cannot create its folder {path.parent} "
                          f"({exc.strerror})") from None


def _epoch_ns(log: FlightLog) -> int:
    return int(log.metadata.get("run", {}).get("started_wall_ns", 0))


def mavlink_records(log: FlightLog) -> list[tuple[int, bytes]]:
    """(log time ns, raw frame) of every MAVLink message, both directions, in time order."""
    rows = [(t, bytes.fromhex(d["raw_hex"])) for topic in T.MAVLINK
            for t, d in log.topic(topic)]
    rows.sort(key=lambda r: r[0])          # stable: same-time messages keep their order
    return rows


def export_tlog(log: FlightLog, path: str | Path) -> int:
    path = Path(path)
    base = _epoch_ns(log)
    rows = mavlink_records(log)
    _make_folders(path)
    try:
        with open(path, "wb") as f:
            for t_ns, raw in rows:
                f.write(struct.pack(">Q", (base + t_ns) // 1000) + raw)
    except OSError as exc:
        raise ExportError(f"{path}: cannot be written ({exc.strerror})") from None
    return len(rows)


def can_messages(log: FlightLog) -> list[can.Message]:
    base = _epoch_ns(log)
    out = []
    for t_ns, d in log.topic(T.CAN_JOINT_BUS):
        data = bytes.fromhex(d["data_hex"])
        out.append(can.Message(timestamp=(base + t_ns) * 1e-9, arbitration_id=d["arbitration_id"],
                               is_extended_id=d["is_extended_id"], dlc=d["dlc"], data=data,
                               channel="vcan0"))
    return out


def export_can(log: FlightLog, path: str | Path) -> int:
    """Write the joint-bus frames with python-can's writer for the file's extension."""
    path = Path(path)
    if path.suffix not in CAN_FORMATS:
        raise ExportError(f"{path}: the extension must be one of {', '.join(CAN_FORMATS)}")
    messages = can_messages(log)
    _make_folders(path)
    try:
        with can.Logger(str(path)) as writer:
            for m in messages:
                writer.on_message_received(m)
    except OSError as exc:
        raise ExportError(f"{path}: cannot be written ({exc.strerror})") from None
    return len(messages)
