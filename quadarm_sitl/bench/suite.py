"""`quadarm-sitl bench`: every figure `repeats` times in one run, beside its baseline
(quadarm_sitl.bench, the list), written to bench.json and bench.md."""

from __future__ import annotations

import json
import statistics
import tempfile
from pathlib import Path

from quadarm_sitl.bench.baselines import pacing_loop, udp_ping_pong_ms
from quadarm_sitl.bench.flights import CONTENDING_PAIRS, contention, run_flight
from quadarm_sitl.bench.markdown import markdown
from quadarm_sitl.bench.sweep import SWEEP_FLIGHTS, sweep_speedup
from quadarm_sitl.bench.ticks import inproc_tick_cpu, inproc_tick_parts, tick_breakdown_us


def stats(values) -> dict:
    v = [float(x) for x in values]
    return {"median": statistics.median(v), "min": min(v), "max": max(v), "n": len(v)}


def run_bench(out_dir: Path, quick: bool, repeats: int, controller: str | None = None,
              vehicle: str | None = None) -> dict:
    """`controller`: a --controller spec to bench instead of the paper's controller;
    `vehicle`: a --vehicle (paper, pelican or a TOML path) instead of the run file's."""
    from quadarm_sitl.config import load_run_config

    out_dir.mkdir(parents=True, exist_ok=True)
    tick_s = load_run_config().dt_s        # the run file's tick: the pacing loop's period
    who = ["--controller", controller] if controller else []
    who += ["--vehicle", vehicle] if vehicle else []
    scenario = (["--scenario", "builtin:short_hop"] if quick else []) + who
    rt_scenario = scenario
    tmp = Path(tempfile.mkdtemp(prefix="quadarm-bench-"))
    runs = {"lockstep_log_on": [], "lockstep_live": [], "lockstep_log_off": [], "inproc": [],
            "realtime": []}
    baselines = {"udp": [], "pacing": [], "breakdown": [], "parts": [], "cpu": []}
    sweeps, contended = [], []
    for i in range(repeats):
        runs["lockstep_log_on"].append(run_flight([*scenario, "--log", str(tmp / f"l{i}.mcap")], tmp, f"on{i}"))
        # the same with the live view's server up (any free port) and no client
        runs["lockstep_live"].append(run_flight([*scenario, "--log", str(tmp / f"v{i}.mcap"),
                                                 "--live", "0"], tmp, f"live{i}"))
        runs["lockstep_log_off"].append(run_flight([*scenario, "--no-log"], tmp, f"off{i}"))
        runs["inproc"].append(run_flight([*scenario, "--transport", "inproc", "--no-log"], tmp, f"in{i}"))
        runs["realtime"].append(run_flight([*rt_scenario, "--mode", "realtime", "--no-log"], tmp, f"rt{i}"))
        baselines["udp"].append(udp_ping_pong_ms(500 if quick else 3000))
        baselines["pacing"].append(pacing_loop(1.0 if quick else 30.0, tick_s))
        baselines["breakdown"].append(tick_breakdown_us(100 if quick else 500, controller,
                                                        vehicle))
        baselines["parts"].append(inproc_tick_parts(quick, controller, vehicle))
        baselines["cpu"].append(inproc_tick_cpu(quick, controller, vehicle))
        contended.append(contention(tmp, ["--scenario", "builtin:short_hop", *who]))
        sweeps.append(sweep_speedup(tmp / f"sweep{i}", quick, vehicle))
    rtf = lambda key: stats([s["rtf"] for s in runs[key]])                      # noqa: E731
    rt = runs["realtime"]
    floor_rtf = [tick_s * 1e6 / b["floor_total"] for b in baselines["breakdown"]]
    result = {
        "quick": quick, "repeats": repeats, "controller": controller or "paper",
        "vehicle": vehicle or "paper",
        "lockstep_rtf_log_on": rtf("lockstep_log_on"),
        "lockstep_rtf_live": rtf("lockstep_live"),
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
        **_process_cpu(runs["lockstep_log_on"], baselines),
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
        "lockstep_rtf_live / lockstep_rtf_log_on": med(result["lockstep_rtf_live"]) / med(result["lockstep_rtf_log_on"]),
        "lockstep_rtf_log_off / floor_rtf": med(result["lockstep_rtf_log_off"]) / med(result["baseline_floor_rtf"]),
        "inproc_rtf / floor_rtf": med(result["inproc_rtf"]) / med(result["baseline_floor_rtf"]),
        "realtime_miss_pct - pacing_miss_pct": med(result["realtime_deadline_miss_pct"]) - med(result["baseline_pacing_miss_pct"]),
        "latency_p50 / udp_rtt_p50": med(result["latency_p50_ms"]) / med(result["baseline_udp_rtt_ms"]["p50"]),
        "lockstep_cpu / inproc_cpu": med(result["lockstep_cpu_aba"]["both"]) / med(result["inproc_cpu_aba"]),
        "simulator_cpu / inproc_cpu_less_controller": med(result["lockstep_cpu_aba"]["simulator"]) / med(result["inproc_cpu_aba_less_controller"]),
    }
    result["targets"] = {
        "lockstep CPU <= 1.5x in-process": result["ratios"]["lockstep_cpu / inproc_cpu"] <= 1.5,
        "simulator CPU <= 1.3x in-process less the controller": result["ratios"]["simulator_cpu / inproc_cpu_less_controller"] <= 1.3,
        "controller's wire work <= 25 ABA": med(result["controller_wire_aba"]) <= 25,
        "lockstep RTF >= 0.6x the floor's": result["ratios"]["lockstep_rtf_log_on / floor_rtf"] >= 0.6,
        "latency_p99 <= 1.0 ms": med(result["latency_p99_ms"]) <= 1.0,
        "lockstep_rtf_log_on >= 12": med(result["lockstep_rtf_log_on"]) >= 12,
        "inproc_rtf >= 30": med(result["inproc_rtf"]) >= 30,
        "--live, no client: >= 0.95 of log on": result["ratios"]["lockstep_rtf_live / lockstep_rtf_log_on"] >= 0.95,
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


def _process_cpu(lockstep: list[dict], baselines: dict) -> dict:
    """Each lockstep process's CPU time a tick (the summary's `wire.cpu_time_s`: each
    process's own clock from tick 0 to its report, and of it the wire's work in the
    simulator and the step in the controller), in ABA units of CPU time, beside the
    in-process tick's (log on) and its controller part. What is not the wire's in each
    process (the simulator's flight, the controller's step) is the in-process work done
    once a tick after a wait instead of back to back: its ratio to the in-process part is
    what the machine makes of that (cold caches after a sleep)."""
    aba = statistics.median(c["aba_cpu_us"] for c in baselines["cpu"])
    inproc = [c["tick_cpu_us"] / aba for c in baselines["cpu"]]
    part = statistics.median(p["parts_aba"]["controller"] for p in baselines["parts"])

    def per_tick(key):
        return [s["wire"]["cpu_time_s"][key] / s["wire"]["lockstep"]["ticks"] * 1e6 / aba
                for s in lockstep]
    sim, ctl = per_tick("simulator"), per_tick("controller")
    sim_wire, step = per_tick("simulator_wire"), per_tick("controller_step")
    return {"inproc_cpu_aba": stats(inproc),
            "inproc_cpu_aba_less_controller": stats([v - part for v in inproc]),
            "lockstep_cpu_aba": {"simulator": stats(sim), "controller": stats(ctl),
                                 "both": stats([a + b for a, b in zip(sim, ctl)]),
                                 "simulator_wire": stats(sim_wire),
                                 "simulator_flight": stats([a - b for a, b in zip(sim, sim_wire)]),
                                 "controller_step": stats(step)},
            "controller_wire_aba": stats([a - b for a, b in zip(ctl, step)]),
            "controller_step_over_inproc": stats([v / part for v in step]),
            "aba_cpu_us": stats([c["aba_cpu_us"] for c in baselines["cpu"]])}
