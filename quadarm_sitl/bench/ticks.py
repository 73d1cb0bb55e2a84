"""One tick, taken apart: the cost of each part of a wire tick (plant, controller, the
codecs, socket I/O, logging) and the in-process tick part by part in ABA units."""

from __future__ import annotations

import socket
import tempfile
import time
from pathlib import Path

import numpy as np


def tick_breakdown_us(n: int = 300, controller: str | None = None,
                      vehicle: str | None = None) -> dict:
    """Cost of each part of one tick, in microseconds (median of n); `vehicle` as
    --vehicle (default: the run file's)."""
    from quadarm_iface.joint_bus import FrameAssembler, JointBusCodec, JointState, JointTorque
    from quadarm_iface.mavlink_wire import MavlinkCodec
    from quadarm_sitl.commands.loading import vehicle_overrides
    from quadarm_sitl.config import load_run_config
    from quadarm_sitl.flight.controllers import build_controller
    from quadarm_sitl.flight.inputs import flight_start
    from quadarm_sitl.flightlog.recorder import FlightRecorder

    cfg = load_run_config(overrides=vehicle_overrides(vehicle, None))
    dt = cfg.dt_s
    plant, sensors, reference = flight_start(cfg)
    hover_n = cfg.vehicle.hover_thrust_n
    ctl = build_controller(cfg, controller, reference)
    out = {}

    def timed(name, fn):
        samples = []
        for _ in range(n):
            t0 = time.perf_counter()
            fn()
            samples.append((time.perf_counter() - t0) * 1e6)
        out[name] = float(np.median(samples))

    state = {"k": 0}

    def plant_step():
        plant.step(np.full(4, hover_n), np.zeros(5), dt)

    def controller_step():
        truth = plant.truth()
        meas, _, _ = sensors.sample(state["k"], truth)
        ctl.step(state["k"] * dt, meas)
        state["k"] += 1

    timed("plant_step", plant_step)
    timed("controller_step", controller_step)
    out["floor_total"] = out["plant_step"] + out["controller_step"]
    sim_mav = MavlinkCodec(1, 1, (1, 191), ("HIL_ACTUATOR_CONTROLS",))
    ctl_mav = MavlinkCodec(1, 191, (1, 1), ("ATTITUDE", "LOCAL_POSITION_NED"))
    att = sim_mav.attitude(0, [0.1, 0.2, 0.3], [0, 0, 0])
    hil = ctl_mav.actuator_controls(0, [5.0] * 4, 100.0)
    att_bytes, hil_bytes = sim_mav.pack(att), ctl_mav.pack(hil)
    timed("mavlink_encode", lambda: ctl_mav.encode(hil))
    timed("mavlink_decode", lambda: sim_mav.parse(hil_bytes))
    codec = JointBusCodec()
    js = JointState(1, np.zeros(5), 0, True, False)
    frames = codec.encode_state(js)
    asm = FrameAssembler("state")
    timed("can_encode_3_frames", lambda: codec.encode_state(js))
    timed("can_decode_3_frames", lambda: [asm.add(*codec.decode(f)) for f in frames])
    timed("can_encode_torque_3_frames",
          lambda: codec.encode_torque(JointTorque(1, np.zeros(5), 0)))
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    a.bind(("127.0.0.1", 0))
    b.bind(("127.0.0.1", 0))
    addr = b.getsockname()

    def udp_io():
        a.sendto(att_bytes, addr)
        b.recvfrom(2048)
    timed("udp_send_recv", udp_io)
    a.close()
    b.close()
    with tempfile.TemporaryDirectory() as tmp:
        rec = FlightRecorder(Path(tmp) / "b.mcap", {}, 1, "bench")
        truth = plant.truth()
        tree = plant.frame_tree
        x = np.zeros(6)
        from quadarm_iface.types import Commands
        cmd = Commands(np.full(4, 5.0), np.zeros(5))
        state["k"] = 1

        def log_tick():
            k = state["k"]
            rec.truth(k, k * dt, truth, tree, x, x)
            rec.commands(k * dt, cmd, "controller")
            internals = ctl.internals() if hasattr(ctl, "internals") else None
            if internals is not None:
                rec.internals(k * dt, internals)
            state["k"] += 1
        timed("logging_per_tick", log_tick)
        rec.finish()
    return out


def _bench_config(quick: bool, vehicle: str | None):
    from quadarm_sitl.commands.loading import vehicle_overrides
    from quadarm_sitl.config import load_run_config

    overrides = vehicle_overrides(vehicle, None)
    if quick:
        overrides["scenario"] = "builtin:short_hop"
    return load_run_config(overrides=overrides)


def inproc_tick_parts(quick: bool, controller: str | None = None,
                      vehicle: str | None = None) -> dict:
    """The in-process tick of the run (short_hop when `quick`), log on, part by part in us
    and in ABA units (quadarm_sitl.bench.tick_cost.tick_in_aba_units)."""
    from quadarm_sitl.bench.tick_cost import tick_in_aba_units

    return tick_in_aba_units(_bench_config(quick, vehicle), controller, log=True)


def inproc_tick_cpu(quick: bool, controller: str | None = None,
                    vehicle: str | None = None) -> dict:
    """The in-process tick of the run, log on, in CPU time (us and ABA units of CPU time),
    the measure the wire's processes are held to."""
    from quadarm_sitl.bench.tick_cost import tick_cpu_in_aba_units

    return tick_cpu_in_aba_units(_bench_config(quick, vehicle), log=True,
                                 controller_spec=controller)
