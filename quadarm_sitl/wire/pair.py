"""`quadarm-sitl run --transport wire`: the simulator and the controller as two processes.

Where the joint bus is `udp_multicast` and no namespace was made yet, the run re-executes
itself inside a private network namespace (`unshare -rn`, loopback up, multicast routed to
lo), so that the multicast never leaves the machine. Both processes are children of the
run; they are ended when the task is done, on Ctrl-C, or when either dies. With `run --gcs
PORT` the run in the host's namespace relays the simulator's ground-station stream out of
the private one (`GcsRelay`, a quadarm_sitl.wire.relay.SocketpairRelay: one end of a
socketpair passed down to the simulator, the other relayed to 127.0.0.1:PORT and back).

The run's one summary from the two reports: quadarm_sitl.wire.reports.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from quadarm_sitl.exits import EXIT_CONTROLLER_FAILED
from quadarm_sitl.wire.relay import SocketpairRelay

NETNS_ENV = "QUADARM_SITL_NETNS"
NETNS_SETUP = "ip link set lo up && ip route add 224.0.0.0/4 dev lo && exec \"$0\" \"$@\""


def _die_with_parent() -> None:
    """In the child, before exec: SIGTERM when the parent dies (even by SIGKILL), so that
    a killed run never leaves its processes behind (Linux prctl PR_SET_PDEATHSIG)."""
    import ctypes
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except OSError:            # no glibc: a child of a killed run may then outlive it
        pass                   # (in the child before exec: nothing may be printed here)


def in_private_netns() -> bool:
    return os.environ.get(NETNS_ENV) == "1"


class GcsRelay(SocketpairRelay):
    """The ground station's relay: between the simulator's end of the socketpair
    (`inner`) and a UDP socket on 127.0.0.1 (an ephemeral port) that sends to
    127.0.0.1:`port` only and takes datagrams from that address only: a ground station
    listening there (`udpin:127.0.0.1:PORT`) sees the vehicle and is answered. Nothing is
    sent anywhere but 127.0.0.1; a datagram that finds no room is dropped."""

    def __init__(self, port: int):
        super().__init__("gcs-relay")
        self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._udp.bind(("127.0.0.1", 0))
        self.gcs = ("127.0.0.1", port)
        self.counts = {"to_gcs": 0, "from_gcs": 0, "foreign": 0, "dropped": 0}
        self.watch(self.outer, self._to_gcs)
        self.watch(self._udp, self._from_gcs)
        self.start()

    def _to_gcs(self, data: bytes, _addr) -> None:
        self._forward(lambda: self._udp.sendto(data, self.gcs), "to_gcs")

    def _from_gcs(self, data: bytes, addr) -> None:
        if addr != self.gcs:
            self.counts["foreign"] += 1
            return
        self._forward(lambda: self.outer.send(data), "from_gcs")

    def _forward(self, send, account: str) -> None:
        try:
            send()
            self.counts[account] += 1
        except OSError:
            self.counts["dropped"] += 1


def reexec_in_netns(argv: list[str], pass_fds: tuple[int, ...] = ()) -> int:
    """Run `python -m quadarm_sitl.cli argv...` inside a new user + network namespace
    (`pass_fds`: descriptors the run inside keeps, the ground station's socketpair end)."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        print("quadarm-sitl: udp_multicast needs a private network namespace, but "
              "`unshare` or `ip` is missing (util-linux, iproute2)", file=sys.stderr)
        return 2
    env = dict(os.environ, **{NETNS_ENV: "1"})
    cmd = ["unshare", "-rn", "sh", "-c", NETNS_SETUP, sys.executable, "-m",
           "quadarm_sitl.cli", *argv]
    proc = subprocess.Popen(cmd, env=env, preexec_fn=_die_with_parent, pass_fds=pass_fds)

    def pass_on_sigterm(_signum, _frame):    # `kill` of this run: the pair ends at once
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
    signal.signal(signal.SIGTERM, pass_on_sigterm)
    while True:
        try:
            return proc.wait()
        except KeyboardInterrupt:
            # A terminal's Ctrl-C reaches the whole process group; a SIGINT sent to
            # this process alone is passed on after a moment.
            signal.signal(signal.SIGINT, signal.SIG_IGN)    # one interrupt is enough
            try:
                return proc.wait(10.0)
            except subprocess.TimeoutExpired:
                proc.send_signal(signal.SIGINT)


def _stop_at_next_tick(sim: subprocess.Popen, controller: subprocess.Popen,
                      sig: signal.Signals, timeout_s: float = 5.0) -> None:
    """`sig` (SIGINT or SIGTERM) to both at once, then wait (bounded) for their reports
    and the log; `_end` then stops what is still running."""
    for proc in (sim, controller):
        if proc.poll() is None:
            try:
                proc.send_signal(sig)
            except ProcessLookupError:
                pass
    end = time.monotonic() + timeout_s
    for proc in (sim, controller):
        try:
            proc.wait(max(0.1, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass


def _end(proc: subprocess.Popen, timeout_s: float = 3.0) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _python(role: str) -> list[str]:
    """The interpreter line of one process; with QUADARM_SITL_PROFILE=DIR it runs under
    cProfile and leaves DIR/<role>.prof (for `python -m pstats`)."""
    out = os.environ.get("QUADARM_SITL_PROFILE")
    profile = ["-m", "cProfile", "-o", str(Path(out) / f"{role}.prof")] if out else []
    return [sys.executable, *profile, "-m", "quadarm_sitl.cli"]


def run_pair(common: list[str], sim_extra: list[str], progress: bool,
             sim_fds: tuple[int, ...] = (), controller_extra: list[str] = ()
             ) -> tuple[int, dict | None, dict | None]:
    """Start controller and simulator with the same options; wait; return their reports:
    the simulator's is the run's summary, merged already (`merge` of it returns it as it
    is), the controller's as it wrote it. `sim_fds`: descriptors the simulator inherits."""
    tmp = Path(tempfile.mkdtemp(prefix="quadarm-sitl-"))
    sim_json, ctl_json = tmp / "sim.json", tmp / "controller.json"
    controller = subprocess.Popen([*_python("controller"), "controller", *common,
                                   *controller_extra, "--report", str(ctl_json)],
                                  preexec_fn=_die_with_parent)
    # the simulator merges the controller's report into the summary it writes (the log's
    # and sim.json), so that the log holds the run's final summary
    sim = subprocess.Popen([*_python("sim"), "sim", *common, *sim_extra,
                            "--summary", str(sim_json), "--controller-report", str(ctl_json),
                            "--controller-pid", str(controller.pid),
                            *(["--progress"] if progress else [])], preexec_fn=_die_with_parent,
                           pass_fds=sim_fds)
    rc = 0
    stopped_by = []                 # the signal that interrupted this run: passed on as is

    def interrupt(signum, _frame):
        if not stopped_by:                                  # one interrupt is enough
            stopped_by.append(signal.Signals(signum))
            raise KeyboardInterrupt
    signal.signal(signal.SIGINT, interrupt)
    signal.signal(signal.SIGTERM, interrupt)
    try:
        while True:
            if sim.poll() is not None:
                break
            if controller.poll() is not None and controller.returncode != 0:
                if controller.returncode != EXIT_CONTROLLER_FAILED:     # it said why already
                    print(f"quadarm-sitl: the controller exited ({controller.returncode}); "
                          "waiting for the simulator's failsafe", file=sys.stderr)
                sim.wait(30)
                break
            time.sleep(0.05)
        rc = sim.returncode if sim.returncode is not None else 1
        try:
            controller.wait(10)
        except subprocess.TimeoutExpired:
            print("quadarm-sitl: the controller did not end after the run; stopping it",
                  file=sys.stderr)
    except KeyboardInterrupt:
        # Ctrl-C, or SIGTERM (also the parent death signal when the `run` above this one
        # was SIGKILLed): the same signal to both at once; they end the run at the next
        # tick and write their summary and log. A terminal's SIGINT has reached them
        # already; a second one is harmless.
        rc = 130
        signal.signal(signal.SIGINT, signal.SIG_IGN)        # one interrupt is enough
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        _stop_at_next_tick(sim, controller, stopped_by[0] if stopped_by else signal.SIGINT)
    finally:
        _end(sim)
        _end(controller)
    load = lambda p: json.loads(p.read_text()) if p.exists() else None   # noqa: E731
    reports = load(sim_json), load(ctl_json)
    shutil.rmtree(tmp, ignore_errors=True)
    return rc, reports[0], reports[1]
