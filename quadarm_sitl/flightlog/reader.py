"""Reading a flight log (MCAP) written by the recorder: the analysis side only reads.

`read_log` works on finished files (summary section, indexes) and on files cut short by
a killed process: it then reads the records in order up to the last complete chunk
(`records_before_the_cut`, which `quadarm-sitl recover` uses too). A path that is not an
MCAP file at all raises `NotAFlightLog`.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Iterator

import numpy as np
import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.records import Channel, McapRecord, Message, Metadata

from quadarm_iface.types import Commands

from quadarm_sitl.flightlog import topics as T

MCAP_MAGIC = b"\x89MCAP0\r\n"
RECOVERED = "recovered"          # metadata written by `quadarm-sitl recover` into its copy

# What reading a cut file raises at the cut: the file ends inside a record (EndOfFile, a
# short struct), or inside a chunk's compressed data.
CUT_ERRORS = (McapError, struct.error, zstandard.ZstdError, ValueError)


class NotAFlightLog(ValueError):
    """The path is not an MCAP file that can be read (missing, a folder, another format)."""


@dataclass(frozen=True)
class LoggedTruth:
    """One `/truth/state` record: the plant's ground truth as the log holds it (the fields
    of the simulator's `PlantTruth`, which the metrics read; the reader's own type, so that
    reading a log does not load the plant and Pinocchio)."""
    t_s: float
    p_world_m: np.ndarray
    euler_zyx_rad: np.ndarray
    v_world_m_s: np.ndarray
    omega_body_rad_s: np.ndarray
    q_joint_rad: np.ndarray
    qd_joint_rad_s: np.ndarray
    ee_p_world_m: np.ndarray
    ee_R_world: np.ndarray          # 3 x 3
    ee_euler_zyx_rad: np.ndarray
    rotor_thrust_n: np.ndarray

    @classmethod
    def from_record(cls, d: dict) -> "LoggedTruth":
        return cls(t_s=d["t_s"], p_world_m=np.array(d["p_world_m"]),
                   euler_zyx_rad=np.array(d["euler_zyx_rad"]),
                   v_world_m_s=np.array(d["v_world_m_s"]),
                   omega_body_rad_s=np.array(d["omega_body_rad_s"]),
                   q_joint_rad=np.array(d["q_joint_rad"]),
                   qd_joint_rad_s=np.array(d["qd_joint_rad_s"]),
                   ee_p_world_m=np.array(d["ee_p_world_m"]),
                   ee_R_world=np.array(d["ee_R_world"]).reshape(3, 3),
                   ee_euler_zyx_rad=np.array(d["ee_euler_zyx_rad"]),
                   rotor_thrust_n=np.array(d["rotor_thrust_n"]))


@dataclass
class FlightLog:
    path: Path
    complete: bool          # False: cut short (no summary section), or a recovered copy of such
    metadata: dict[str, dict] = field(default_factory=dict)
    messages: dict[str, list] = field(default_factory=dict)   # topic -> [(log_time_ns, obj)]

    def topic(self, name: str) -> list:
        return self.messages.get(name, [])

    @property
    def config(self) -> dict:
        return json.loads(self.metadata.get("run", {}).get("config", "{}"))

    @property
    def recovered_from(self) -> str | None:
        """The cut log this file was recovered from (`quadarm-sitl recover`), else None."""
        return self.metadata.get(RECOVERED, {}).get("from")

    @property
    def run_info(self) -> dict:
        """The `run` metadata (seed, transport, mode, git revision, ...), as strings."""
        return self.metadata.get("run", {})

    @property
    def run_summary(self) -> dict | None:
        """The run's final summary (metadata `summary`), None when the run wrote none."""
        s = self.metadata.get("summary")
        return json.loads(s["json"]) if s else None

    def truths(self) -> list[LoggedTruth]:
        return [LoggedTruth.from_record(d) for _t, d in self.topic(T.TRUTH)]

    def commands(self) -> list[Commands]:
        return [Commands(np.array(d["rotor_thrust_n"]), np.array(d["joint_torque_nm"]))
                for _t, d in self.topic(T.COMMANDS)]


def _decode(topic: str, data: bytes):
    return json.loads(data) if topic in T.JSON else data


def check_is_mcap(path: Path) -> None:
    """Raise NotAFlightLog, naming the path, unless it is a readable file that starts as
    MCAP files do."""
    if not path.exists():
        raise NotAFlightLog(f"{path}: no such file")
    if path.is_dir():
        raise NotAFlightLog(f"{path}: is a directory, not a flight log (.mcap)")
    try:
        with path.open("rb") as f:
            start = f.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise NotAFlightLog(f"{path}: cannot be read ({exc.strerror})") from None
    if start != MCAP_MAGIC:
        raise NotAFlightLog(f"{path}: not an MCAP file (it does not start with the MCAP magic)")


def records_before_the_cut(f: IO[bytes]) -> Iterator[McapRecord]:
    """The records of an MCAP file in file order, those inside chunks included, up to the
    first one that is cut off (a killed run) or damaged."""
    if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
        return
    stream = StreamReader(f, skip_magic=True, emit_chunks=False)
    try:
        yield from stream.records
    except CUT_ERRORS:
        return


def _holds_the_whole_run(metadata: dict[str, dict]) -> bool:
    """A file with its summary section holds the whole run, unless it is the recovered
    copy of a log that was cut short."""
    recovered = metadata.get(RECOVERED)
    return recovered is None or recovered.get("was_complete") == "true"


def read_log(path: str | Path, topics: tuple[str, ...] | None = None,
             progress=None) -> FlightLog:
    path = Path(path)
    check_is_mcap(path)
    try:
        with path.open("rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None:
                raise McapError("no summary")
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            log = FlightLog(path, complete=_holds_the_whole_run(metadata), metadata=metadata)
            for _schema, channel, message in reader.iter_messages(
                    topics=list(topics) if topics else None, log_time_order=True):
                log.messages.setdefault(channel.topic, []).append(
                    (message.log_time, _decode(channel.topic, message.data)))
                if progress:
                    progress(1)
            return log
    except (McapError, EOFError, OSError, ValueError, AssertionError):
        return _read_truncated(path, topics)


def _read_truncated(path: Path, topics) -> FlightLog:
    """Records in file order up to the first one that is cut off (a killed run)."""
    log = FlightLog(path, complete=False)
    channels: dict[int, str] = {}
    with path.open("rb") as f:
        for record in records_before_the_cut(f):
            if isinstance(record, Channel):
                channels[record.id] = record.topic
            elif isinstance(record, Metadata):
                log.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Message):
                topic = channels.get(record.channel_id)
                if topic is not None and (not topics or topic in topics):
                    log.messages.setdefault(topic, []).append(
                        (record.log_time, _decode(topic, record.data)))
    for rows in log.messages.values():
        rows.sort(key=lambda r: r[0])
    return log
