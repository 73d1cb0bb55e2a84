"""One conformance case: a run file of its own, the simulator (`python -m quadarm_sitl.cli
sim`) and the user's command as children of this process, their exit times, the
simulator's summary.

Every process signalled here is one this module started: the simulator (a child) and the
command (a child that leads a process group of its own, so that a shell wrapper's
children end with it). Nothing is ever looked up by name.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

DISCOVERY_TIMEOUT_S = 10.0     # how long the simulator waits for the first HEARTBEAT
LOST_AFTER_S = 3.0             # lockstep: a silent command is given up after this (wall)
                               # (default of --discovery-timeout-s)
AFTER_SIM_S = 5.0              # how long a command may outlive the simulator before it is ended
CASE_TIMEOUT_S = 90.0          # a case that takes longer than this is stopped


@dataclass
class Case:
    name: str
    what: str                  # what is sent, for the table
    mode: str = "lockstep"
    wire: dict = field(default_factory=dict)     # [wire] keys of the simulator's run file
    faults: list = field(default_factory=list)   # --fault KEY=VALUE of the simulator
    late_start_s: float = 0.0  # the command starts this long after the simulator


@dataclass
class Outcome:
    case: Case
    summary: dict | None
    sim_rc: int | None
    cmd_rc: int | None
    sim_start: float
    sim_exit: float | None     # time.monotonic() of each exit (None: was still running)
    cmd_start: float
    cmd_exit: float | None
    cmd_stopped: bool          # the command did not end by itself: it was ended here
    sim_log: Path
    cmd_log: Path
    discovery_timeout_s: float = DISCOVERY_TIMEOUT_S

    @property
    def cmd_after_sim_s(self) -> float | None:
        """How long the command ran on after the simulator ended."""
        if self.sim_exit is None or self.cmd_exit is None:
            return None
        return self.cmd_exit - self.sim_exit

    def tail(self, which: str = "cmd", lines: int = 3) -> str:
        path = self.cmd_log if which == "cmd" else self.sim_log
        try:
            text = path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return " | ".join(text[-lines:])


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    return repr(v)


def write_run_file(path: Path, scenario: str, wire: dict,
                   discovery_timeout_s: float = DISCOVERY_TIMEOUT_S) -> None:
    body = [f"scenario = {_toml_value(scenario)}", "", "[wire]",
            f"discovery_timeout_s = {discovery_timeout_s}"]
    body += [f"{k} = {_toml_value(v)}" for k, v in wire.items()]
    path.write_text("\n".join(body) + "\n")


def _die_with_parent() -> None:
    from quadarm_sitl.wire.pair import _die_with_parent as die
    die()


def _command_child() -> None:
    """In the command's child before exec: a process group of its own, SIGTERM when
    this process dies."""
    os.setpgid(0, 0)
    _die_with_parent()


def _stop(proc: subprocess.Popen, group: bool, timeout_s: float = 3.0) -> None:
    """SIGTERM, then SIGKILL, to a child still running (and its group, for the command)."""
    if proc.poll() is not None:
        return

    def send(sig):
        try:
            if group:
                os.killpg(proc.pid, sig)       # the group this module made for it
            else:
                proc.send_signal(sig)
        except ProcessLookupError:
            pass
    send(signal.SIGTERM)
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        send(signal.SIGKILL)
        proc.wait()


def run_case(case: Case, command: list[str], workdir: Path, scenario: str,
             telemetry: bool, discovery_timeout_s: float = DISCOVERY_TIMEOUT_S) -> Outcome:
    """Fly one case with a fresh pair; bounded by CASE_TIMEOUT_S."""
    d = workdir / case.name
    d.mkdir(parents=True, exist_ok=True)
    run_file, summary_path = d / "run.toml", d / "summary.json"
    summary_path.unlink(missing_ok=True)
    # lockstep: a command that stops answering is given up after LOST_AFTER_S of silence
    # (a run's default is 30 s), so that its case ends soon; nothing else changes
    wire = ({"lockstep_lost_after_s": LOST_AFTER_S} if case.mode == "lockstep" else {}) | case.wire
    write_run_file(run_file, scenario, wire, discovery_timeout_s)
    sim_cmd = [sys.executable, "-m", "quadarm_sitl.cli", "sim", "--config", str(run_file),
               "--can-interface", "udp_multicast", "--mode", case.mode,
               "--summary", str(summary_path)]
    for f in case.faults:
        sim_cmd += ["--fault", f]
    if not telemetry:
        sim_cmd.append("--no-telemetry")
    user_cmd = [a.replace("{mode}", case.mode) for a in command]
    env = dict(os.environ, QUADARM_SITL_CONFORMANCE_CASE=case.name,
               QUADARM_SITL_CONFORMANCE_MODE=case.mode)
    sim_log, cmd_log = d / "simulator.log", d / "command.log"
    procs: dict[str, subprocess.Popen] = {}
    starts: dict[str, float] = {}
    exits: dict[str, float] = {}

    def start(role: str) -> None:
        log = open(sim_log if role == "sim" else cmd_log, "wb")
        try:
            if role == "sim":
                procs[role] = subprocess.Popen(sim_cmd, stdin=subprocess.DEVNULL, stdout=log,
                                               stderr=subprocess.STDOUT, env=env,
                                               preexec_fn=_die_with_parent)
            else:
                procs[role] = subprocess.Popen(user_cmd, stdin=subprocess.DEVNULL, stdout=log,
                                               stderr=subprocess.STDOUT, env=env,
                                               preexec_fn=_command_child)
        finally:
            log.close()
        starts[role] = time.monotonic()

    def poll() -> None:
        for role, proc in procs.items():
            if role not in exits and proc.poll() is not None:
                exits[role] = time.monotonic()

    stopped = False
    try:
        if case.late_start_s > 0:
            start("sim")
            end = time.monotonic() + case.late_start_s
            while time.monotonic() < end:
                poll()
                time.sleep(0.01)
            start("cmd")
        else:
            start("cmd")                 # as `run` does: the controller first
            start("sim")
        deadline = starts["sim"] + CASE_TIMEOUT_S
        while time.monotonic() < deadline:
            poll()
            if "sim" in exits and ("cmd" in exits or time.monotonic() > exits["sim"] + AFTER_SIM_S):
                break
            if "cmd" in exits and "sim" in exits:
                break
            time.sleep(0.005)
        poll()
    finally:
        if "cmd" in procs and procs["cmd"].poll() is None:
            stopped = True
        for role in ("cmd", "sim"):
            if role in procs:
                _stop(procs[role], group=role == "cmd")
    try:
        summary = json.loads(summary_path.read_text())
    except (OSError, ValueError):
        summary = None
    return Outcome(case, summary, procs["sim"].returncode, procs["cmd"].returncode,
                   starts["sim"], exits.get("sim"), starts["cmd"], exits.get("cmd"),
                   stopped, sim_log, cmd_log, discovery_timeout_s)
