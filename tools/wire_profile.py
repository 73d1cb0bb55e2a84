#!/usr/bin/env python3
"""Where each process of a lockstep flight spends its CPU: the simulator and the controller
run as `quadarm-sitl run` runs them (udp_multicast joint bus, a private network namespace),
each under cProfile timed by its own CPU clock (user + system, time.process_time).

Prints, per process: CPU per tick, the socket calls per tick and their CPU per tick (the
kernel's share of the wire: what no Python codec can take away), and the functions with the
most CPU of their own.

`--socket-floor` also times the same socket calls back to back (hot caches, no flight
between them): a multicast send with its two deliveries, a unicast send and receive, an
empty select.

Usage: python tools/wire_profile.py [--scenario builtin:paper_helix] [--no-log] [--top 15]
       [--socket-floor]
(needs `unshare -rn` and `ip`, as the tests' namespaces do)
"""

from __future__ import annotations

import argparse
import os
import pstats
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from quadarm_sitl.wire.pair import NETNS_SETUP

SOCKET_CALLS = ("sendto", "recv", "recvfrom", "recv_into", "recvfrom_into", "select",
                "poll")

PROFILED = """
import cProfile, signal, sys, time
out, args = sys.argv[1], sys.argv[2:]
sys.argv = ["quadarm-sitl", *args]
profile = cProfile.Profile(time.process_time)
def dump(*_):
    profile.disable(); profile.dump_stats(out)
signal.signal(signal.SIGTERM, lambda *_: (dump(), sys.exit(0)))
profile.enable()
try:
    from quadarm_sitl.cli import main
    main()
except SystemExit:
    pass
finally:
    dump()
"""


def fly(work: Path, scenario: str, log: bool) -> int:
    """Both processes, profiled, in a namespace of their own; the ticks flown."""
    script = work / "profiled.py"
    script.write_text(PROFILED)
    common = ["--scenario", scenario, "--mode", "lockstep", "--can-interface", "udp_multicast"]
    py = sys.executable
    shell = (f"{py} {script} {work}/controller.prof controller {' '.join(common)} "
             f"--report {work}/controller.json & C=$!; "
             f"{py} {script} {work}/simulator.prof sim {' '.join(common)} "
             f"--summary {work}/sim.json --controller-pid $C "
             + (f"--log {work}/flight.mcap" if log else "--no-log") + "; wait $C")
    subprocess.run(["unshare", "-rn", "sh", "-c", NETNS_SETUP, "sh", "-c", shell],
                   check=True, capture_output=True, text=True)
    import json
    return json.loads((work / "sim.json").read_text())["wire"]["lockstep"]["ticks"]


SOCKET_FLOOR = """
import select, socket, struct, time
group, port, n = "239.74.163.9", 43199, 50000
def member():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind(("", port))
    s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                 struct.pack("4sl", socket.inet_aton(group), socket.INADDR_ANY))
    return s
a, b = member(), member()
u1, u2 = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
u1.bind(("127.0.0.1", 0)); u2.bind(("127.0.0.1", 0)); dst = u2.getsockname()
data = bytes(40)
def cpu_us(call):
    t = time.process_time()
    for _ in range(n):
        call()
    return (time.process_time() - t) / n * 1e6
multicast = cpu_us(lambda: (a.sendto(data, (group, port)), a.recv(64), b.recv(64)))
unicast = cpu_us(lambda: (u1.sendto(data, dst), u2.recvfrom(512)))
idle = cpu_us(lambda: select.select([u2], [], [], 0))
print(f"multicast send + 2 deliveries {multicast:.1f} us, unicast send + receive "
      f"{unicast:.1f} us, empty select {idle:.1f} us (CPU, back to back)")
"""


def socket_floor() -> None:
    subprocess.run(["unshare", "-rn", "sh", "-c", NETNS_SETUP, sys.executable, "-c",
                    SOCKET_FLOOR], check=True)


def report(path: Path, ticks: int, top: int) -> None:
    stats = pstats.Stats(str(path))
    total = stats.total_tt
    calls = {}
    for (filename, _line, name), (_cc, n, own, _cum, _callers) in stats.stats.items():
        if filename == "~" and any(f"'{c}'" in name or f".{c}>" in name
                                   for c in SOCKET_CALLS):
            calls[name] = (n, own)
    kernel = sum(own for _n, own in calls.values())
    print(f"\n## {path.stem}: {total / ticks * 1e6:.0f} us of CPU a tick "
          f"({ticks} ticks); socket calls {kernel / ticks * 1e6:.0f} us a tick\n")
    print("| socket call | calls a tick | us a call | us a tick |\n| --- | --- | --- | --- |")
    for name, (n, own) in sorted(calls.items(), key=lambda kv: -kv[1][1]):
        print(f"| `{name}` | {n / ticks:.2f} | {own / n * 1e6:.1f} | {own / ticks * 1e6:.1f} |")
    print(f"\nthe {top} functions with the most CPU of their own (us a tick):\n")
    rows = sorted(stats.stats.items(), key=lambda kv: -kv[1][2])[:top]
    for (filename, line, name), (_cc, n, own, _cum, _callers) in rows:
        where = name if filename == "~" else f"{Path(filename).name}:{line}({name})"
        print(f"- {own / ticks * 1e6:7.1f}  {n / ticks:5.2f} calls  {where}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="builtin:paper_helix")
    p.add_argument("--no-log", action="store_true", help="fly without the MCAP log")
    p.add_argument("--top", type=int, default=15)
    p.add_argument("--socket-floor", action="store_true",
                   help="also time the socket calls back to back")
    args = p.parse_args()
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        print("wire_profile: needs unshare and ip (a private network namespace)",
              file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        ticks = fly(work, args.scenario, not args.no_log)
        for name in ("simulator", "controller"):
            report(work / f"{name}.prof", ticks, args.top)
    if args.socket_floor:
        print()
        socket_floor()
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    sys.exit(main())
