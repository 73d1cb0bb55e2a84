"""Run a job of tests/netns_jobs.py inside a private network namespace made for it.

The namespace (`unshare -rn`, loopback up, multicast routed to lo) keeps python-can's
udp_multicast joint bus and every UDP socket of the job on this machine.
"""

import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

from quadarm_sitl.wire.pair import NETNS_ENV, NETNS_SETUP

JOBS = Path(__file__).with_name("netns_jobs.py")


def have_netns() -> bool:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    probe = subprocess.run(["unshare", "-rn", "sh", "-c", NETNS_SETUP, "true"],
                           capture_output=True, timeout=30)
    return probe.returncode == 0


def in_netns(cmd: list[str]) -> list[str]:
    """`cmd` in a private network namespace of its own: what a local Ray instance opens
    (it listens on every interface and names the machine's outward address) stays there."""
    return ["unshare", "-rn", "sh", "-c", NETNS_SETUP, *cmd]


def run_job(job: str, *args: str, timeout: float = 300, jobs: str = JOBS.name) -> dict:
    """Run `job` of tests/<jobs> (netns_jobs.py, or fuzz_jobs.py) in a namespace of its own."""
    env = dict(os.environ, **{NETNS_ENV: "1"})
    proc = subprocess.run(["unshare", "-rn", "sh", "-c", NETNS_SETUP, sys.executable,
                           str(JOBS.with_name(jobs)), job, *args],
                          capture_output=True, text=True, timeout=timeout, env=env)
    assert proc.returncode == 0, f"job {job} failed:\n{proc.stdout}\n{proc.stderr}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


def free_ports(n: int) -> list[int]:
    """n UDP ports on 127.0.0.1 free a moment ago (for pairs run in this process, outside a
    namespace)."""
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports
