"""`quadarm-sitl bench`: how fast and how steady, against the floor of this machine.

Every figure is measured `repeats` times in this one run and reported as
{median, min, max}, beside its baseline measured in the same run:
- the unit that travels between machines: one Pinocchio `aba` call on the run's model,
  timed in the same run; the in-process tick and each of its parts (truth, sensors,
  reference, controller, failsafe, metrics, plant, log, the loop itself: they add up to
  the tick) in microseconds and in those ABA units (quadarm_sitl.flight.tick_cost);
- lockstep wire RTF (log on / off) and in-process RTF, against the floor: one plant step
  plus one controller step in a loop with no I/O;
- contention: 4 lockstep pairs at once (each `run` in its own namespace), their RTFs
  summed, over one pair alone (the same flight);
- real time: tick period and deadline misses against a bare 250 Hz pacing loop, and
  sensor-to-actuation latency against a bare UDP ping-pong between two processes;
- the cost per 4 ms tick, broken down: plant, controller, MAVLink and CAN encode/decode,
  socket I/O, logging;
- the sweep speed-up: the wall time of 8 in-process flights flown by `quadarm-sitl sweep`
  (a local Ray instance, its start included) over the wall time of the same 8 flights
  flown one after another by `quadarm-sitl run`.
A benchmark is a tool: nothing here asserts a wall time.
"""

from __future__ import annotations

import json
import select
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

CLI = [sys.executable, "-m", "quadarm_sitl.cli"]
TICK_S = 0.004                 # the pacing loop's period: the paper conditions' tick


def stats(values) -> dict:
    v = [float(x) for x in values]
    return {"median": statistics.median(v), "min": min(v), "max": max(v), "n": len(v)}


def _run(args: list[str], tmp: Path, name: str) -> dict:
    out = tmp / f"{name}.json"
    proc = subprocess.run([*CLI, "run", "--quiet", "--summary", str(out), *args],
                          capture_output=True, text=True, timeout=3600)
    if proc.returncode != 0 or not out.exists():
        raise RuntimeError(f"bench run {' '.join(args)} failed: {proc.stderr[-2000:]}")
    return json.loads(out.read_text())


# -- baselines -----------------------------------------------------------------------
ECHO = ("import socket,sys\ns=socket.socket(socket.AF_INET,socket.SOCK_DGRAM)\n"
        "s.bind(('127.0.0.1',0))\nprint(s.getsockname()[1],flush=True)\n"
        "while True:\n d,a=s.recvfrom(2048)\n if d==b'stop': break\n s.sendto(d,a)\n")


def udp_ping_pong_ms(n: int) -> dict:
    """Round trips of a 60-byte datagram to an echo process on 127.0.0.1."""
    echo = subprocess.Popen([sys.executable, "-c", ECHO], stdout=subprocess.PIPE, text=True)
    try:
        port = int(echo.stdout.readline())
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(1.0)
        rtt = []
        payload = b"x" * 60
        for _ in range(n):
            t0 = time.perf_counter()
            s.sendto(payload, ("127.0.0.1", port))
            s.recvfrom(2048)
            rtt.append((time.perf_counter() - t0) * 1e3)
        s.sendto(b"stop", ("127.0.0.1", port))
        s.close()
    finally:
        echo.wait(5)
    return {"p50": float(np.percentile(rtt, 50)), "p99": float(np.percentile(rtt, 99))}


def pacing_loop(seconds: float) -> dict:
    """A bare 250 Hz loop paced as the simulator paces (select until the deadline)."""
    n = round(seconds / TICK_S)
    starts = []
    t0 = time.perf_counter()
    for k in range(n):
        deadline = t0 + k * TICK_S
        while (left := deadline - time.perf_counter()) > 0:
            select.select([], [], [], left)
        starts.append(time.perf_counter())
    starts = np.asarray(starts)
    lateness = starts - t0 - np.arange(n) * TICK_S
    periods = np.diff(starts) * 1e3
    return {"deadline_miss_pct": float(100 * np.mean(lateness > TICK_S)),
            "tick_period_ms": {"p50": float(np.percentile(periods, 50)),
                               "p99": float(np.percentile(periods, 99)),
                               "max": float(periods.max())}}


def tick_breakdown_us(n: int = 300, controller: str | None = None,
                      vehicle: str | None = None) -> dict:
    """Cost of each part of one 4 ms tick, in microseconds (median of n); `vehicle` as
    --vehicle (default: the run file's)."""
    from quadarm_iface.joint_bus import FrameAssembler, JointBusCodec, JointState, JointTorque
    from quadarm_iface.mavlink_wire import MavlinkCodec
    from quadarm_sitl.commands.common import vehicle_overrides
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


def inproc_tick_parts(quick: bool, controller: str | None = None,
                      vehicle: str | None = None) -> dict:
    """The in-process tick of the run (short_hop when `quick`), log on, part by part in us
    and in ABA units (quadarm_sitl.flight.tick_cost.tick_in_aba_units)."""
    from quadarm_sitl.commands.common import vehicle_overrides
    from quadarm_sitl.config import load_run_config
    from quadarm_sitl.flight.tick_cost import tick_in_aba_units

    overrides = vehicle_overrides(vehicle, None)
    if quick:
        overrides["scenario"] = "builtin:short_hop"
    return tick_in_aba_units(load_run_config(overrides=overrides), controller, log=True)


CONTENDING_PAIRS = 4


def contention(tmp: Path, args: list[str]) -> dict:
    """One lockstep pair alone, then CONTENDING_PAIRS at once (each `run` in its own
    network namespace, log off): the sum of their RTFs over the RTF alone, and whether
    every flight equals the one alone (lockstep under load)."""
    alone = _run([*args, "--no-log"], tmp, "alone")
    procs, outs = [], []
    for i in range(CONTENDING_PAIRS):
        out = tmp / f"pair{i}.json"
        outs.append(out)
        procs.append(subprocess.Popen([*CLI, "run", "--quiet", "--no-log", "--summary",
                                       str(out), *args], stdout=subprocess.DEVNULL,
                                      stderr=subprocess.PIPE, text=True))
    for p in procs:
        _out, err = p.communicate(timeout=3600)
        if p.returncode != 0:
            raise RuntimeError(f"bench contention run failed: {err[-2000:]}")
    pairs = [json.loads(o.read_text()) for o in outs]
    metrics = ("ee_pos_err_max_m", "ee_rot_err_max_rad", "rotor_thrust_min_n",
               "rotor_thrust_max_n", "ee_pos_err_final_m")
    return {"alone_rtf": alone["rtf"], "total_rtf": sum(s["rtf"] for s in pairs),
            "ratio": sum(s["rtf"] for s in pairs) / alone["rtf"],
            "identical": all(all(s[k] == alone[k] for k in metrics) for s in pairs)}


# -- many flights at once ------------------------------------------------------------
SWEEP_FLIGHTS = 8


def sweep_speedup(folder: Path, quick: bool, vehicle: str | None = None) -> dict:
    """One measurement: 8 in-process flights (seeds 1..8 of the paper task, short_hop when
    `quick`) by `quadarm-sitl sweep SWEEP.toml --out DIR` (a local Ray instance, started
    and stopped by the command: all of it is timed), then the same 8 flights
    (DIR/flights/<id>/run.toml) by `quadarm-sitl run --transport inproc --config ...`, one
    after another. The flights use the paper controller (a sweep has no --controller)."""
    import tomli_w

    from quadarm_sitl.config.files import VEHICLES
    folder.mkdir(parents=True, exist_ok=True)
    base = {"scenario": "builtin:short_hop" if quick else "builtin:paper_helix"}
    if vehicle:
        base["vehicle"] = vehicle if vehicle in VEHICLES else str(Path(vehicle).resolve())
    sweep_file = folder / "sweep.toml"
    sweep_file.write_text(tomli_w.dumps({"sweep": {"name": "bench"}, "base": base,
                                         "axes": {"seed": {"range": [1, SWEEP_FLIGHTS]}}}))
    out = folder / "out"
    t0 = time.perf_counter()
    proc = subprocess.run([*CLI, "sweep", str(sweep_file), "--out", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=3600)
    sweep_s = time.perf_counter() - t0
    flights = sorted(p.parent for p in (out / "flights").glob("*/summary.json")) \
        if out.exists() else []
    if proc.returncode != 0 or len(flights) != SWEEP_FLIGHTS:
        raise RuntimeError(f"bench sweep failed ({len(flights)} flights): "
                           f"{proc.stderr[-2000:]}")
    failed = [f.name for f in flights if json.loads((f / "summary.json").read_text()).get("error")]
    if failed:
        raise RuntimeError(f"bench sweep: flights {failed} failed (see {out})")
    t0 = time.perf_counter()
    for f in flights:
        one = subprocess.run([*CLI, "run", "--transport", "inproc", "--config",
                              str(f / "run.toml"), "--no-log", "--quiet"],
                             capture_output=True, text=True, timeout=3600)
        if one.returncode not in (0, 1):                 # 1: diverged, still a flight
            raise RuntimeError(f"bench run {f / 'run.toml'} failed: {one.stderr[-2000:]}")
    serial_s = time.perf_counter() - t0
    return {"sweep_s": sweep_s, "serial_s": serial_s, "ratio": sweep_s / serial_s}


def run_bench(out_dir: Path, quick: bool, repeats: int, controller: str | None = None,
              vehicle: str | None = None) -> dict:
    """`controller`: a --controller spec to bench instead of the paper's controller;
    `vehicle`: a --vehicle (paper, pelican or a TOML path) instead of the run file's."""
    out_dir.mkdir(parents=True, exist_ok=True)
    who = ["--controller", controller] if controller else []
    who += ["--vehicle", vehicle] if vehicle else []
    scenario = (["--scenario", "builtin:short_hop"] if quick else []) + who
    rt_scenario = scenario
    tmp = Path(tempfile.mkdtemp(prefix="quadarm-bench-"))
    runs = {"lockstep_log_on": [], "lockstep_log_off": [], "inproc": [], "realtime": []}
    baselines = {"udp": [], "pacing": [], "breakdown": [], "parts": []}
    sweeps, contended = [], []
    for i in range(repeats):
        runs["lockstep_log_on"].append(_run([*scenario, "--log", str(tmp / f"l{i}.mcap")], tmp, f"on{i}"))
        runs["lockstep_log_off"].append(_run([*scenario, "--no-log"], tmp, f"off{i}"))
        runs["inproc"].append(_run([*scenario, "--transport", "inproc", "--no-log"], tmp, f"in{i}"))
        runs["realtime"].append(_run([*rt_scenario, "--mode", "realtime", "--no-log"], tmp, f"rt{i}"))
        baselines["udp"].append(udp_ping_pong_ms(500 if quick else 3000))
        baselines["pacing"].append(pacing_loop(1.0 if quick else 30.0))
        baselines["breakdown"].append(tick_breakdown_us(100 if quick else 500, controller,
                                                        vehicle))
        baselines["parts"].append(inproc_tick_parts(quick, controller, vehicle))
        contended.append(contention(tmp, ["--scenario", "builtin:short_hop", *who]))
        sweeps.append(sweep_speedup(tmp / f"sweep{i}", quick, vehicle))
    rtf = lambda key: stats([s["rtf"] for s in runs[key]])                      # noqa: E731
    rt = runs["realtime"]
    floor_rtf = [TICK_S * 1e6 / b["floor_total"] for b in baselines["breakdown"]]
    result = {
        "quick": quick, "repeats": repeats, "controller": controller or "paper",
        "vehicle": vehicle or "paper",
        "lockstep_rtf_log_on": rtf("lockstep_log_on"),
        "lockstep_rtf_log_off": rtf("lockstep_log_off"),
        "inproc_rtf": rtf("inproc"),
        "realtime_deadline_miss_pct": stats([s["wire"]["realtime"]["deadline_miss_pct"] for s in rt]),
        "baseline_pacing_miss_pct": stats([b["deadline_miss_pct"] for b in baselines["pacing"]]),
        "latency_p50_ms": stats([s["wire"]["lockstep"]["reply_latency_ms"]["p50"] for s in rt]),
        "latency_p99_ms": stats([s["wire"]["lockstep"]["reply_latency_ms"]["p99"] for s in rt]),
        "realtime_tick_period_ms": {
            p: stats([s["wire"]["realtime"]["tick_period_ms"][p] for s in rt])
            for p in ("p50", "p99", "max")},
        "baseline_pacing_period_ms": {
            p: stats([b["tick_period_ms"][p] for b in baselines["pacing"]])
            for p in ("p50", "p99", "max")},
        "baseline_udp_rtt_ms": {p: stats([b[p] for b in baselines["udp"]]) for p in ("p50", "p99")},
        "baseline_floor_rtf": stats(floor_rtf),
        "breakdown_us_per_tick": {k: stats([b[k] for b in baselines["breakdown"]])
                                  for k in baselines["breakdown"][0]},
        "aba_us": stats([p["aba_us"] for p in baselines["parts"]]),
        "inproc_tick_us": stats([p["tick_us"] for p in baselines["parts"]]),
        "inproc_tick_aba": stats([p["tick_aba"] for p in baselines["parts"]]),
        "inproc_parts_us": {k: stats([p["parts_us"][k] for p in baselines["parts"]])
                            for k in baselines["parts"][0]["parts_us"]},
        "inproc_parts_aba": {k: stats([p["parts_aba"][k] for p in baselines["parts"]])
                             for k in baselines["parts"][0]["parts_aba"]},
        "contention_ratio": stats([c["ratio"] for c in contended]),
        "contention_identical": all(c["identical"] for c in contended),
        "contending_pairs": CONTENDING_PAIRS,
        "sweep_speedup": stats([w["ratio"] for w in sweeps]),
        "sweep_wall_s": stats([w["sweep_s"] for w in sweeps]),
        "serial_wall_s": stats([w["serial_s"] for w in sweeps]),
        "sweep_flights": SWEEP_FLIGHTS,
    }
    med = lambda d: d["median"]                                                # noqa: E731
    result["ratios"] = {
        "lockstep_rtf_log_on / floor_rtf": med(result["lockstep_rtf_log_on"]) / med(result["baseline_floor_rtf"]),
        "lockstep_rtf_log_off / floor_rtf": med(result["lockstep_rtf_log_off"]) / med(result["baseline_floor_rtf"]),
        "inproc_rtf / floor_rtf": med(result["inproc_rtf"]) / med(result["baseline_floor_rtf"]),
        "realtime_miss_pct - pacing_miss_pct": med(result["realtime_deadline_miss_pct"]) - med(result["baseline_pacing_miss_pct"]),
        "latency_p50 / udp_rtt_p50": med(result["latency_p50_ms"]) / med(result["baseline_udp_rtt_ms"]["p50"]),
    }
    result["targets"] = {
        "lockstep_rtf_log_on >= 12": med(result["lockstep_rtf_log_on"]) >= 12,
        "inproc_rtf >= 30": med(result["inproc_rtf"]) >= 30,
        "inproc_tick <= 60 ABA": med(result["inproc_tick_aba"]) <= 60,
        "4 pairs >= 1.5x one alone, identical": (med(result["contention_ratio"]) >= 1.5
                                                 and result["contention_identical"]),
        "realtime misses <= pacing + 0.5 pp": result["ratios"]["realtime_miss_pct - pacing_miss_pct"] <= 0.5,
        "latency_p50 <= 0.5 ms": med(result["latency_p50_ms"]) <= 0.5,
        "sweep_speedup <= 0.6": med(result["sweep_speedup"]) <= 0.6,
    }
    (out_dir / "bench.json").write_text(json.dumps(result, indent=2) + "\n")
    (out_dir / "bench.md").write_text(markdown(result))
    return result


def markdown(r: dict) -> str:
    f = lambda d, u="": f"{d['median']:.3g}{u} ({d['min']:.3g} .. {d['max']:.3g})"  # noqa: E731
    lines = [f"# quadarm-sitl bench ({'quick' if r['quick'] else 'full'}, {r['repeats']} repeats: "
             "median (min .. max))", "",
             f"Vehicle {r.get('vehicle', 'paper')}, controller {r.get('controller', 'paper')}.", "",
             "| figure | value | baseline (same run) | ratio / target |", "| --- | --- | --- | --- |",
             f"| lockstep wire RTF, log on | {f(r['lockstep_rtf_log_on'], 'x')} | floor RTF {f(r['baseline_floor_rtf'], 'x')} | {r['ratios']['lockstep_rtf_log_on / floor_rtf']:.2f} of the floor; target >= 12x: {'met' if r['targets']['lockstep_rtf_log_on >= 12'] else 'NOT met'} |",
             f"| lockstep wire RTF, log off | {f(r['lockstep_rtf_log_off'], 'x')} | floor RTF | {r['ratios']['lockstep_rtf_log_off / floor_rtf']:.2f} of the floor |",
             f"| in-process RTF | {f(r['inproc_rtf'], 'x')} | floor RTF | {r['ratios']['inproc_rtf / floor_rtf']:.2f} of the floor; target >= 30x: {'met' if r['targets']['inproc_rtf >= 30'] else 'NOT met'} |",
             f"| in-process tick (log on) | {f(r['inproc_tick_us'], ' us')} = {f(r['inproc_tick_aba'], ' ABA')} | one ABA call {f(r['aba_us'], ' us')} | target <= 60 ABA: {'met' if r['targets']['inproc_tick <= 60 ABA'] else 'NOT met'} |",
             f"| {r['contending_pairs']} lockstep pairs at once, RTFs summed | {f(r['contention_ratio'], 'x')} one pair alone | flights identical to the one alone: {'yes' if r['contention_identical'] else 'NO'} | target >= 1.5x: {'met' if r['targets']['4 pairs >= 1.5x one alone, identical'] else 'NOT met'} |",
             f"| real-time deadline misses | {f(r['realtime_deadline_miss_pct'], ' %')} | bare pacing loop {f(r['baseline_pacing_miss_pct'], ' %')} | {r['ratios']['realtime_miss_pct - pacing_miss_pct']:+.2f} pp; target <= +0.5 pp: {'met' if r['targets']['realtime misses <= pacing + 0.5 pp'] else 'NOT met'} |",
             f"| real-time tick period p50 / p99 / max | {f(r['realtime_tick_period_ms']['p50'], ' ms')} / {f(r['realtime_tick_period_ms']['p99'], ' ms')} / {f(r['realtime_tick_period_ms']['max'], ' ms')} | {f(r['baseline_pacing_period_ms']['p50'], ' ms')} / {f(r['baseline_pacing_period_ms']['p99'], ' ms')} / {f(r['baseline_pacing_period_ms']['max'], ' ms')} | |",
             f"| sensor-to-actuation latency p50 | {f(r['latency_p50_ms'], ' ms')} | UDP ping-pong p50 {f(r['baseline_udp_rtt_ms']['p50'], ' ms')} | {r['ratios']['latency_p50 / udp_rtt_p50']:.1f}x; target <= 0.5 ms: {'met' if r['targets']['latency_p50 <= 0.5 ms'] else 'NOT met'} |",
             f"| sensor-to-actuation latency p99 | {f(r['latency_p99_ms'], ' ms')} | UDP ping-pong p99 {f(r['baseline_udp_rtt_ms']['p99'], ' ms')} | |",
             f"| sweep of {r['sweep_flights']} in-process flights (`quadarm-sitl sweep`, Ray start included), wall time | {f(r['sweep_wall_s'], ' s')} | one after another (`quadarm-sitl run`) {f(r['serial_wall_s'], ' s')} | speed-up ratio {f(r['sweep_speedup'])}; target <= 0.6: {'met' if r['targets']['sweep_speedup <= 0.6'] else 'NOT met'} |",
             "", "Cost per 4 ms tick (us, median over repeats of per-call medians):", "",
             "| part | us |", "| --- | --- |"]
    lines += [f"| {k} | {f(v)} |" for k, v in r["breakdown_us_per_tick"].items()]
    lines += ["", "The in-process tick part by part (log on; the parts add up to the tick):", "",
              "| part | us | ABA units |", "| --- | --- | --- |"]
    lines += [f"| {k} | {f(r['inproc_parts_us'][k])} | {f(r['inproc_parts_aba'][k])} |"
              for k in r["inproc_parts_us"]]
    return "\n".join(lines) + "\n"
