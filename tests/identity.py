"""Lockstep bit-identity, the one comparison of the tests: two lockstep flights of the same
run are the same flight bit for bit (SPEC.md, "Lockstep"), however busy the machine.

- Their summaries (`summary_differences`, `assert_same_summary`): on every key, nested
  ones included, the value's JSON text equal, but for the keys that measure the wall
  clock (WALL_CLOCK), the wire's counts of re-sent traffic when either flight re-sent a
  tick (RESENT_TRAFFIC), and the sections a test names as apart by design (a fuzzer's
  counters, a ground station's requests).
- Their logs (`log_messages`, `assert_same_log`): message for message, topic, log time
  and bytes, but for /flight/status (the wall clock); when either re-sent a tick, the
  messages without what a re-send adds (`without_resends`).
"""

from __future__ import annotations

import json
import re

from mcap.reader import make_reader

from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.sweeps.results import flatten

# Summary keys (flattened; a key and everything under it) that measure the wall clock,
# never compared: found by diffing standalone flights of the same run file, alone and
# beside CPU hogs. Nothing else differs.
WALL_CLOCK = {
    "wall_time_s": "the flight's wall time",
    "rtf": "sim time / wall time",
    "wire.lockstep.reply_latency_ms": "wall time from a tick's data to its answer",
    "wire.controller.rates_hz": "messages per second of wall time",
    "wire.cpu_time_s": "each process's CPU time",
    "wire.simulator.cpu_time_s": "the simulator's CPU time, in its own summary",
    "wire.simulator.wire_cpu_s": "of it the wire's work",
    # a ground station is sent a HEARTBEAT each second of wall time too
    "wire.ground_station.heartbeats_by_wall_time": "HEARTBEATs by the wall clock",
    "wire.ground_station.sent": "the messages sent to it, those HEARTBEATs included",
    "wire.simulator.ground_station.heartbeats_by_wall_time": "the same, in the simulator's",
    "wire.simulator.ground_station.sent": "the same, in the simulator's",
    # a tick's data is sent again after lockstep_timeout_s (50 ms) of wall time without
    # an answer: how often that happens depends on how busy the machine is
    "wire.lockstep.stalls": "ticks re-sent after a wall-clock time-out",
    "wire.lockstep.resends": "re-sends after a wall-clock time-out",
    "wire.lockstep.longest_stall": "the tick re-sent most, and how often",
    "faults.observed.lockstep.stalls": "wire.lockstep.stalls, in the faults report",
    "faults.observed.lockstep.resends": "wire.lockstep.resends, in the faults report",
}
# A re-sent tick's datagrams and frames are counted again by both ends (in the wire's
# streams and in the faults report's injected / observed streams): those counters are
# compared only when neither flight re-sent a tick. The flight itself, its ticks, misses
# and failsafe ticks, is compared always: lockstep does not move on before the answer
# is in.
RESENT_TRAFFIC = re.compile(r"wire\.(mavlink_[a-z_]+|can_joint_[a-z]+)\."
                            r"|faults\.(injected|observed)\.(udp|can)\.")


def _under(key: str, prefixes) -> bool:
    return any(key == p or key.startswith(p + ".") for p in prefixes)


def resent(summary: dict) -> bool:
    return bool(((summary.get("wire") or {}).get("lockstep") or {}).get("resends"))


def summary_differences(a: dict, b: dict, apart: tuple[str, ...] = ()) -> list[str]:
    """Where two lockstep flights' summaries differ, one line a key: every key of the
    flattened summaries but the wall clock's, the re-sent traffic when either re-sent, and
    those under `apart` (flattened prefixes, e.g. "wire")."""
    skip = (*WALL_CLOCK, *apart)
    either_resent = resent(a) or resent(b)
    fa, fb = ({k: v for k, v in flatten(s).items() if not _under(k, skip)} for s in (a, b))
    out = []
    if set(fa) != set(fb):
        out.append(f"keys only in the first: {sorted(set(fa) - set(fb))}, "
                   f"only in the second: {sorted(set(fb) - set(fa))}")
    for key in sorted(set(fa) & set(fb)):
        if either_resent and RESENT_TRAFFIC.match(key):
            continue
        if json.dumps(fa[key]) != json.dumps(fb[key]):          # repr: bit for bit
            out.append(f"{key}: {fa[key]!r} against {fb[key]!r}")
    return out


def assert_same_summary(a: dict, b: dict, apart: tuple[str, ...] = ()) -> None:
    differences = summary_differences(a, b, apart)
    assert not differences, "not the same flight:\n" + "\n".join(differences)


def log_messages(path, topics=None) -> list[tuple[str, int, bytes]]:
    """(topic, log time, bytes) of every message of the log (of `topics` only, if given)
    but the wall-clock ones (/flight/status), sorted; read by the indexed reader, so the
    log must be complete."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None, f"{path}: no summary section"
        return sorted((ch.topic, m.log_time, m.data)
                      for _s, ch, m in reader.iter_messages(
                          topics=None if topics is None else list(topics))
                      if ch.topic not in T.STATUS)


def _is_resend(message) -> bool:
    topic, _t, data = message
    return topic == T.WIRE_EVENTS and json.loads(data)["event"] == "resend"


def resends(messages) -> int:
    return sum(map(_is_resend, messages))


def _copy_key(message):
    """What a re-send's copy shares with its original (docs/log-format.md): the topic, the
    log time and the bytes; a peer HEARTBEAT, logged at the tick being flown when it came,
    only the topic and its wire bytes (which hold its sequence number)."""
    topic, _t, data = message
    if topic == T.MAVLINK_CONTROLLER_TO_SIM and b'"name":"HEARTBEAT"' in data:
        return topic, json.loads(data)["raw_hex"]
    return message


def without_resends(messages) -> set:
    """A log's messages without what a re-send adds: the re-send events and the copies."""
    return {_copy_key(m) for m in messages if not _is_resend(m)}


def assert_same_log(path_a, path_b, topics=None) -> None:
    """The two logs message for message (of `topics`, if given); when either re-sent a
    tick, only the copies a re-send adds may differ."""
    a, b = log_messages(path_a, topics), log_messages(path_b, topics)
    assert a, f"{path_a}: no message"
    if not resends(a) and not resends(b):
        assert a == b, "not the same log: " + _first_difference(a, b)
    else:
        assert without_resends(a) == without_resends(b), \
            "not the same log but for re-sends: " + _first_difference(
                sorted(without_resends(a), key=repr), sorted(without_resends(b), key=repr))


def _first_difference(a: list, b: list) -> str:
    for i, (x, y) in enumerate(zip(a, b)):
        if x != y:
            return f"message {i}: {x!r:.300} against {y!r:.300}"
    return f"{len(a)} messages against {len(b)}"
