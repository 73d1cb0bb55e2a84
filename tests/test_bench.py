"""The bench is a tool, not a test: this only keeps it working (no wall time is asserted)."""

import json
import subprocess
import sys

import pytest

from netns import in_netns

KEYS = ("lockstep_rtf_log_on", "lockstep_rtf_live", "lockstep_rtf_log_off", "inproc_rtf", "realtime_deadline_miss_pct",
        "baseline_pacing_miss_pct", "latency_p50_ms", "latency_p99_ms", "sweep_speedup",
        "sweep_wall_s", "serial_wall_s")


def test_quick_bench_writes_json_and_table(tmp_path):
    # in a private network namespace: the sweep figure starts a local Ray instance, which
    # listens on every interface (the wire runs make their own namespaces inside it)
    proc = subprocess.run(in_netns([sys.executable, "-m", "quadarm_sitl.cli", "bench",
                                    "--quick", "--repeats", "1", "--out", str(tmp_path)]),
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    result = json.loads((tmp_path / "bench.json").read_text())
    for key in KEYS:
        assert set(result[key]) >= {"median", "min", "max"}, key
        assert result[key]["min"] <= result[key]["median"] <= result[key]["max"]
    for part in ("plant_step", "controller_step", "mavlink_encode", "mavlink_decode",
                 "can_encode_3_frames", "can_decode_3_frames", "udp_send_recv", "logging_per_tick"):
        assert result["breakdown_us_per_tick"][part]["median"] > 0
    assert result["baseline_floor_rtf"]["median"] > 0 and "ratios" in result
    assert "| lockstep wire RTF, log on |" in (tmp_path / "bench.md").read_text()
    assert "sweep_speedup <= 0.6" in result["targets"]
    # the in-process tick part by part, in us and in ABA units: the parts add up to the tick
    assert result["aba_us"]["median"] > 0
    parts = {k: v["median"] for k, v in result["inproc_parts_us"].items()}
    assert set(parts) == {"truth", "sensors", "reference", "controller", "failsafe", "metrics",
                          "plant", "log", "loop"} and min(parts.values()) > 0
    assert sum(parts.values()) == pytest.approx(result["inproc_tick_us"]["median"], rel=0.02)
    # lockstep under load: the pairs at once fly the flight alone
    assert result["contention_identical"] and result["contention_ratio"]["median"] > 0
    assert "| in-process tick (log on) |" in (tmp_path / "bench.md").read_text()
    assert "| sweep of 8 in-process flights" in (tmp_path / "bench.md").read_text()
    # each lockstep process's CPU a tick, from its own clock, beside the in-process tick's
    cpu = result["lockstep_cpu_aba"]
    assert min(cpu["simulator"]["median"], cpu["controller"]["median"]) > 0
    assert cpu["both"]["median"] == pytest.approx(
        cpu["simulator"]["median"] + cpu["controller"]["median"])
    assert "| lockstep CPU a tick, both processes and the log |" in \
        (tmp_path / "bench.md").read_text()


def test_the_process_cpu_figures_are_each_process_over_its_ticks_in_aba_units():
    from quadarm_sitl.bench.suite import _process_cpu
    flight = {"wire": {"cpu_time_s": {"simulator": 0.9, "controller": 0.6,
                                      "simulator_wire": 0.3, "controller_step": 0.36},
                       "lockstep": {"ticks": 1000}}}
    baselines = {"cpu": [{"aba_cpu_us": 3.0, "tick_cpu_us": 600.0}],
                 "parts": [{"parts_aba": {"controller": 80.0}}]}
    out = _process_cpu([flight], baselines)
    assert out["lockstep_cpu_aba"]["simulator"]["median"] == pytest.approx(300.0)   # 900 us
    assert out["lockstep_cpu_aba"]["controller"]["median"] == pytest.approx(200.0)
    assert out["lockstep_cpu_aba"]["both"]["median"] == pytest.approx(500.0)
    assert out["inproc_cpu_aba"]["median"] == pytest.approx(200.0)
    assert out["inproc_cpu_aba_less_controller"]["median"] == pytest.approx(120.0)
    assert out["controller_wire_aba"]["median"] == pytest.approx(80.0)     # 600 - 360 us
    assert out["lockstep_cpu_aba"]["simulator_flight"]["median"] == pytest.approx(200.0)
    assert out["controller_step_over_inproc"]["median"] == pytest.approx(1.5)   # 120 / 80
