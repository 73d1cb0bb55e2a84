"""bench.md: the bench's figures as a table, each beside its baseline and target."""

from __future__ import annotations

def markdown(r: dict) -> str:
    f = lambda d, u="": f"{d['median']:.3g}{u} ({d['min']:.3g} .. {d['max']:.3g})"  # noqa: E731
    lines = [f"# quadarm-sitl bench ({'quick' if r['quick'] else 'full'}, {r['repeats']} repeats: "
             "median (min .. max))", "",
             f"Vehicle {r.get('vehicle', 'paper')}, controller {r.get('controller', 'paper')}.", "",
             "| figure | value | baseline (same run) | ratio / target |", "| --- | --- | --- | --- |",
             f"| lockstep wire RTF, log on | {f(r['lockstep_rtf_log_on'], 'x')} | floor RTF {f(r['baseline_floor_rtf'], 'x')} | {r['ratios']['lockstep_rtf_log_on / floor_rtf']:.2f} of the floor; target >= 0.6 of it: {'met' if r['targets']['lockstep RTF >= 0.6x the floor' + chr(39) + 's'] else 'NOT met'}, >= 12x: {'met' if r['targets']['lockstep_rtf_log_on >= 12'] else 'NOT met'} |",
             f"| lockstep wire RTF, log on, --live without a client | {f(r['lockstep_rtf_live'], 'x')} | log on | {r['ratios']['lockstep_rtf_live / lockstep_rtf_log_on']:.3f} of it; target >= 0.95: {'met' if r['targets']['--live, no client: >= 0.95 of log on'] else 'NOT met'} |",
             f"| lockstep wire RTF, log off | {f(r['lockstep_rtf_log_off'], 'x')} | floor RTF | {r['ratios']['lockstep_rtf_log_off / floor_rtf']:.2f} of the floor |",
             f"| in-process RTF | {f(r['inproc_rtf'], 'x')} | floor RTF | {r['ratios']['inproc_rtf / floor_rtf']:.2f} of the floor; target >= 30x: {'met' if r['targets']['inproc_rtf >= 30'] else 'NOT met'} |",
             f"| in-process tick (log on) | {f(r['inproc_tick_us'], ' us')} = {f(r['inproc_tick_aba'], ' ABA')} | one ABA call {f(r['aba_us'], ' us')} | target <= 60 ABA: {'met' if r['targets']['inproc_tick <= 60 ABA'] else 'NOT met'} |",
             f"| lockstep CPU a tick, both processes and the log | {f(r['lockstep_cpu_aba']['both'], ' ABA')} (simulator {f(r['lockstep_cpu_aba']['simulator'])}, controller {f(r['lockstep_cpu_aba']['controller'])}) | in-process tick, log on, {f(r['inproc_cpu_aba'], ' ABA')} of CPU (one ABA {f(r['aba_cpu_us'], ' us')}) | {r['ratios']['lockstep_cpu / inproc_cpu']:.2f}x; target <= 1.5x: {'met' if r['targets']['lockstep CPU <= 1.5x in-process'] else 'NOT met'} |",
             f"| the simulator process's tick (log on) | {f(r['lockstep_cpu_aba']['simulator'], ' ABA')} | in-process tick less its controller {f(r['inproc_cpu_aba_less_controller'], ' ABA')} | {r['ratios']['simulator_cpu / inproc_cpu_less_controller']:.2f}x; target <= 1.3x: {'met' if r['targets']['simulator CPU <= 1.3x in-process less the controller'] else 'NOT met'} |",
             f"| of the simulator's tick: the wire's work / the flight | {f(r['lockstep_cpu_aba']['simulator_wire'], ' ABA')} / {f(r['lockstep_cpu_aba']['simulator_flight'], ' ABA')} | the same flight in process {f(r['inproc_cpu_aba_less_controller'], ' ABA')} | |",
             f"| the controller process's wire work | {f(r['controller_wire_aba'], ' ABA')} | its process less its step | target <= 25 ABA: {'met' if r['targets']['controller' + chr(39) + 's wire work <= 25 ABA'] else 'NOT met'} |",
             f"| the controller's step in its process, once a tick | {f(r['lockstep_cpu_aba']['controller_step'], ' ABA')} | the same step in process, back to back | {f(r['controller_step_over_inproc'], 'x')} |",
             f"| {r['contending_pairs']} lockstep pairs at once, RTFs summed | {f(r['contention_ratio'], 'x')} one pair alone | flights identical to the one alone: {'yes' if r['contention_identical'] else 'NO'} | target >= 1.5x: {'met' if r['targets']['4 pairs >= 1.5x one alone, identical'] else 'NOT met'} |",
             f"| real-time deadline misses | {f(r['realtime_deadline_miss_pct'], ' %')} | bare pacing loop {f(r['baseline_pacing_miss_pct'], ' %')} | {r['ratios']['realtime_miss_pct - pacing_miss_pct']:+.2f} pp; target <= +0.5 pp: {'met' if r['targets']['realtime misses <= pacing + 0.5 pp'] else 'NOT met'} |",
             f"| real-time tick period p50 / p99 / max | {f(r['realtime_tick_period_ms']['p50'], ' ms')} / {f(r['realtime_tick_period_ms']['p99'], ' ms')} / {f(r['realtime_tick_period_ms']['max'], ' ms')} | {f(r['baseline_pacing_period_ms']['p50'], ' ms')} / {f(r['baseline_pacing_period_ms']['p99'], ' ms')} / {f(r['baseline_pacing_period_ms']['max'], ' ms')} | |",
             f"| sensor-to-actuation latency p50 | {f(r['latency_p50_ms'], ' ms')} | UDP ping-pong p50 {f(r['baseline_udp_rtt_ms']['p50'], ' ms')} | {r['ratios']['latency_p50 / udp_rtt_p50']:.1f}x; target <= 0.5 ms: {'met' if r['targets']['latency_p50 <= 0.5 ms'] else 'NOT met'} |",
             f"| sensor-to-actuation latency p99 | {f(r['latency_p99_ms'], ' ms')} | UDP ping-pong p99 {f(r['baseline_udp_rtt_ms']['p99'], ' ms')} | target <= 1.0 ms: {'met' if r['targets']['latency_p99 <= 1.0 ms'] else 'NOT met'} |",
             f"| sweep of {r['sweep_flights']} in-process flights (`quadarm-sitl sweep`, Ray start included), wall time | {f(r['sweep_wall_s'], ' s')} | one after another (`quadarm-sitl run`) {f(r['serial_wall_s'], ' s')} | speed-up ratio {f(r['sweep_speedup'])}; target <= 0.6: {'met' if r['targets']['sweep_speedup <= 0.6'] else 'NOT met'} |",
             "", "Cost per tick (us, median over repeats of per-call medians):", "",
             "| part | us |", "| --- | --- |"]
    lines += [f"| {k} | {f(v)} |" for k, v in r["breakdown_us_per_tick"].items()]
    lines += ["", "The in-process tick part by part (log on; the parts add up to the tick):", "",
              "| part | us | ABA units |", "| --- | --- | --- |"]
    lines += [f"| {k} | {f(r['inproc_parts_us'][k])} | {f(r['inproc_parts_aba'][k])} |"
              for k in r["inproc_parts_us"]]
    return "\n".join(lines) + "\n"
