"""The `[wire]` table of a run file: ports, ids, the joint bus, lockstep and real-time
limits, signing; checked on load (every error names the field)."""

from __future__ import annotations

import ipaddress

from dataclasses import dataclass

from quadarm_iface.mavlink_wire import MavlinkIds
from quadarm_sim.tomlcheck import ConfigError, Table


@dataclass(frozen=True)
class WireConfig:
    """A run's [wire] settings; each field's default here is the one of its key (the
    shipped run.toml restates them, held equal by tests/test_facts_once.py)."""
    host: str = "127.0.0.1"
    sim_port: int = 14600
    controller_port: int = 14601
    gcs_port: int = 0
    world_frame: str = "enu"
    thrust_full_scale_n: float = 100.0
    can_interface: str = "auto"
    can_channel: str = "vcan0"
    can_group: str = "239.74.163.2"
    can_port: int = 43113
    lockstep_timeout_s: float = 0.05
    lockstep_lost_after_s: float = 30.0
    stale_after_s: float = 0.09
    failsafe_hold_s: float = 0.5
    peer_timeout_s: float = 2.0
    realtime_reply_window: float = 0.5
    realtime_spin_s: float = 0.0
    lockstep_spin_s: float = 0.0
    discovery_timeout_s: float = 120.0
    cpu_affinity: str = "off"
    ids: MavlinkIds = MavlinkIds()
    telemetry: bool = True
    signing_key: bytes | None = None     # [wire] signing_key_file: "" (no key) by default
    instance: int = 0                    # --instance, not a key

    def for_instance(self, n: int) -> "WireConfig":
        """Shift every port and the CAN channel / group by instance n (stride 10 ports)."""
        from dataclasses import replace
        if n == 0:
            return self
        prefix = self.can_channel.rstrip("0123456789")
        base = int(self.can_channel[len(prefix):] or 0)
        group = self.can_group.split(".")
        group[-1] = str(int(group[-1]) + n)
        return replace(self, sim_port=self.sim_port + 10 * n,
                       controller_port=self.controller_port + 10 * n,
                       gcs_port=self.gcs_port + 10 * n if self.gcs_port else 0,
                       can_channel=f"{prefix}{base + n}", can_group=".".join(group),
                       can_port=self.can_port + n, instance=n)


# keys whose rule is gone: their error says what replaced it
RETIRED_KEYS = {
    "lockstep_max_resends": "a lockstep controller is no longer given up after a count of "
                            "re-sends: it is lost when its process ends or after "
                            "lockstep_lost_after_s without a complete answer (set that "
                            "instead)",
}


def wire_from_table(t: Table) -> WireConfig:
    for key, why in RETIRED_KEYS.items():
        if key in t.keys():           # not a key to suggest for a typo
            raise ConfigError(f"{t.path}.{key}: {why}")
    if t.has("cpu_affinity") and t.string("cpu_affinity") == "auto":
        raise ConfigError(f"{t.path}.cpu_affinity: \"auto\" pinned every pair to the same "
                          "two CPUs; it is \"off\" (the default: the kernel places the "
                          "processes) or \"pin\" (a CPU each, for one pair alone on a quiet "
                          "machine)")
    d = WireConfig()
    port = lambda key, default: t.integer(key, default, lo=0, hi=65535)      # noqa: E731
    w = WireConfig(
        host=t.string("host", d.host),
        sim_port=port("sim_port", d.sim_port),
        controller_port=port("controller_port", d.controller_port),
        gcs_port=port("gcs_port", d.gcs_port),
        world_frame=t.string("world_frame", d.world_frame, choices=("enu", "nwu")),
        thrust_full_scale_n=t.number("thrust_full_scale_n", d.thrust_full_scale_n, lo=1.0,
                                     hi=1e4),
        can_interface=t.string("can_interface", d.can_interface,
                               choices=("auto", "socketcan", "udp_multicast", "virtual")),
        can_channel=t.string("can_channel", d.can_channel),
        can_group=t.string("can_group", d.can_group),
        can_port=port("can_port", d.can_port),
        lockstep_timeout_s=t.number("lockstep_timeout_s", d.lockstep_timeout_s, lo=0.001,
                                    hi=10.0),
        lockstep_lost_after_s=t.number("lockstep_lost_after_s", d.lockstep_lost_after_s,
                                       lo=0.1, hi=86400.0),
        stale_after_s=t.number("stale_after_s", d.stale_after_s, lo=0.001, hi=10.0),
        failsafe_hold_s=t.number("failsafe_hold_s", d.failsafe_hold_s, lo=0.0, hi=60.0),
        peer_timeout_s=t.number("peer_timeout_s", d.peer_timeout_s, lo=0.1, hi=600.0),
        realtime_reply_window=t.number("realtime_reply_window", d.realtime_reply_window,
                                       lo=0.0, hi=0.9),
        realtime_spin_s=t.number("realtime_spin_s", d.realtime_spin_s, lo=0.0, hi=0.01),
        lockstep_spin_s=t.number("lockstep_spin_s", d.lockstep_spin_s, lo=0.0, hi=0.01),
        cpu_affinity=t.string("cpu_affinity", d.cpu_affinity, choices=("pin", "off")),
        ids=MavlinkIds(
            sim_system=t.integer("sim_system_id", d.ids.sim_system, lo=1, hi=255),
            sim_component=t.integer("sim_component_id", d.ids.sim_component, lo=1, hi=255),
            controller_system=t.integer("controller_system_id", d.ids.controller_system,
                                        lo=1, hi=255),
            controller_component=t.integer("controller_component_id",
                                           d.ids.controller_component, lo=1, hi=255)),
        telemetry=t.boolean("telemetry", d.telemetry),
        discovery_timeout_s=t.number("discovery_timeout_s", d.discovery_timeout_s, lo=0.1,
                                     hi=3600.0),
        signing_key=_signing_key(t, t.string("signing_key_file", "")),
    )
    t.done()
    try:
        multicast = ipaddress.IPv4Address(w.can_group).is_multicast
    except ValueError:
        multicast = False
    if not multicast:
        raise ConfigError(f"{t.path}.can_group: {w.can_group!r} is not an IPv4 multicast group "
                          "(224.0.0.0 .. 239.255.255.255)")
    return w


def _signing_key(t: Table, path: str) -> bytes | None:
    """MAVLink 2 signing key: a file holding 64 hex digits (or 32 raw bytes); "" = off."""
    if not path:
        return None
    field = f"{t.path}.signing_key_file"
    try:
        raw = open(path, "rb").read()
    except OSError as exc:
        raise ConfigError(f"{field}: cannot read {path!r}: {exc.strerror}") from None
    text = raw.strip()
    try:
        key = bytes.fromhex(text.decode()) if len(text) == 64 else raw
    except (UnicodeDecodeError, ValueError):
        key = b""
    if len(key) != 32:
        raise ConfigError(f"{field}: {path!r} must hold a 32-byte key (64 hex digits)")
    return key
