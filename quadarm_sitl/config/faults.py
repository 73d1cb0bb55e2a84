"""The faults to inject, from the `[faults]` table of a run file or `--fault KEY=VALUE`,
checked on load (the injection itself: `quadarm_sitl.wire.faults`).

Keys (dotted, as on the command line: `--fault udp.loss=0.05 --fault can.loss=0.05`):
  udp.loss, udp.delay_s, udp.jitter_s, udp.duplicate, udp.reorder     both directions
  udp.sim_to_controller.<key>, udp.controller_to_sim.<key>              one direction
  can.loss, can.delay_s (and can.sim_to_controller.*, can.controller_to_sim.*)
  sensor.pose_dropout_s = [t0, t1]     no pose sample is sent in [t0, t1) (sim time)
  sensor.joint_dropout_s = [t0, t1]    joint frames carry the held values, JointFresh = 0
  kill.controller_at_s, kill.simulator_at_s   the process kills itself (SIGKILL) then
Each process injects on what it sends; every injected fault is counted (`FaultyOutput`).
Decisions come from a random stream per output seeded by the run's seed, so a lockstep
run with faults repeats too.
"""

from __future__ import annotations

import tomllib
from dataclasses import asdict, dataclass, field

from quadarm_sim.tomlcheck import ConfigError, Table, shown

STREAMS = ("udp.sim_to_controller", "udp.controller_to_sim",
           "can.sim_to_controller", "can.controller_to_sim")


@dataclass(frozen=True)
class StreamFaults:
    loss: float = 0.0          # probability a message is dropped
    delay_s: float = 0.0       # added latency
    jitter_s: float = 0.0      # + uniform [0, jitter_s)
    duplicate: float = 0.0     # probability a message is sent twice
    reorder: float = 0.0       # probability a message is held back behind the next one

    @property
    def active(self) -> bool:
        return (self.loss > 0 or self.delay_s > 0 or self.jitter_s > 0 or self.duplicate > 0
                or self.reorder > 0)


@dataclass(frozen=True)
class Faults:
    streams: dict = field(default_factory=lambda: {s: StreamFaults() for s in STREAMS})
    pose_dropout_s: tuple[float, float] | None = None
    joint_dropout_s: tuple[float, float] | None = None
    kill_controller_at_s: float | None = None
    kill_simulator_at_s: float | None = None

    def stream(self, name: str) -> StreamFaults:
        return self.streams[name]

    def to_dict(self) -> dict:
        return {"streams": {k: asdict(v) for k, v in self.streams.items() if v.active},
                "pose_dropout_s": self.pose_dropout_s, "joint_dropout_s": self.joint_dropout_s,
                "kill_controller_at_s": self.kill_controller_at_s,
                "kill_simulator_at_s": self.kill_simulator_at_s}


_KEYS = {"udp": ("loss", "delay_s", "jitter_s", "duplicate", "reorder"),
         "can": ("loss", "delay_s")}


def _stream_fields(t: Table, allowed: tuple[str, ...], base: dict) -> dict:
    out = dict(base)
    for key in allowed:
        if t.has(key):
            hi = 1.0 if key in ("loss", "duplicate", "reorder") else 10.0
            out[key] = t.number(key, lo=0.0, hi=hi)
    return out


def faults_from_table(t: Table) -> Faults:
    streams = {}
    for bus in ("udp", "can"):
        bt = t.table(bus)
        both = _stream_fields(bt, _KEYS[bus], {})
        for direction in ("sim_to_controller", "controller_to_sim"):
            dt = bt.table(direction)
            streams[f"{bus}.{direction}"] = StreamFaults(**_stream_fields(dt, _KEYS[bus], both))
            dt.done()
        bt.done()
    s = t.table("sensor")

    def window(key):
        if not s.has(key):
            return None
        a, b = s.vector(key, 2, lo=0.0, hi=1e5)
        if b <= a:
            raise ConfigError(f"{s.path}.{key}: [t0, t1] needs t1 > t0, got {shown(s.raw(key))}")
        return (a, b)
    pose, joint = window("pose_dropout_s"), window("joint_dropout_s")
    s.done()
    k = t.table("kill")
    kill_c = k.number("controller_at_s", lo=0.0, hi=1e5) if k.has("controller_at_s") else None
    kill_s = k.number("simulator_at_s", lo=0.0, hi=1e5) if k.has("simulator_at_s") else None
    k.done()
    t.done()
    return Faults(streams, pose, joint, kill_c, kill_s)


def parse_fault_options(options: list[str]) -> dict:
    """`--fault a.b=V` options -> a nested dict for the [faults] table (V read as TOML)."""
    out: dict = {}
    for opt in options or []:
        key, sep, value = opt.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--fault {opt!r}: expected KEY=VALUE, e.g. udp.loss=0.05")
        try:
            parsed = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            raise ConfigError(f"--fault {opt!r}: {value!r} is not a number, list or string") from None
        node = out
        parts = key.strip().split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--fault {opt!r}: {p} is not a table")
        node[parts[-1]] = parsed
    return out


def merge_tables(base: dict, extra: dict) -> dict:
    out = dict(base)
    for k, v in extra.items():
        out[k] = merge_tables(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


