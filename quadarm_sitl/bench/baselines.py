"""The machine's floor, measured beside every figure: a bare pacing loop (what real time
can keep here) and a UDP ping-pong between two processes (what a round trip costs)."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import numpy as np

from quadarm_sitl.wire import pacing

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


def pacing_loop(seconds: float, tick_s: float) -> dict:
    """A bare loop of the run's tick paced as the simulator paces (quadarm_sitl.wire.pacing),
    its deadline misses counted by the simulator's rule."""
    n = round(seconds / tick_s)
    ticks = pacing.pacing_loop(tick_s, lambda k: k < n)
    _misses, miss_pct = pacing.deadline_misses(ticks.starts_s, ticks.origin_s, tick_s)
    periods = np.diff(ticks.starts_s) * 1e3
    return {"deadline_miss_pct": miss_pct,
            "tick_period_ms": {"p50": float(np.percentile(periods, 50)),
                               "p99": float(np.percentile(periods, 99)),
                               "max": float(periods.max())}}
