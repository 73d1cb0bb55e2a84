"""Jobs that run inside a private network namespace (see tests/netns.py).

Each job starts real `quadarm-sitl sim` / `controller` / `run` processes, watches the
simulator's ground-station output with pymavlink's own mavutil client, does what the
test needs (kill a process, listen, run two instances), and prints one JSON line.
"""

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ["MAVLINK20"] = "1"          # mavutil: parse MAVLink 2
from pymavlink import mavutil          # noqa: E402

GCS_PORT = 14550
PY = [sys.executable, "-m", "quadarm_sitl.cli"]


def write_config(tmp: Path, scenario: str = "builtin:short_hop", **wire) -> Path:
    lines = [f'scenario = "{scenario}"', "[wire]", f"gcs_port = {GCS_PORT}"]
    lines += [f"{k} = {v!r}" if not isinstance(v, str) else f'{k} = "{v}"'
              for k, v in wire.items()]
    cfg = tmp / "run.toml"
    cfg.write_text("\n".join(lines) + "\n")
    return cfg


def start(role: str, cfg: Path, mode: str, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([*PY, role, "--config", str(cfg), "--mode", mode,
                             "--can-interface", "udp_multicast", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def gcs() -> "mavutil.mavudp":
    return mavutil.mavlink_connection(f"udpin:127.0.0.1:{GCS_PORT}", dialect="common")


def wait_for_sim_time(link, stamp_ms: int, timeout_s: float = 120.0) -> int:
    """Block until the ground station sees an ATTITUDE stamped at or after stamp_ms."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        m = link.recv_match(type="ATTITUDE", blocking=True, timeout=1.0)
        if m is not None and m.time_boot_ms >= stamp_ms:
            return m.time_boot_ms
    raise TimeoutError(f"no ATTITUDE at {stamp_ms} ms within {timeout_s} s")


def finish(proc: subprocess.Popen, timeout_s: float) -> dict:
    t0 = time.monotonic()
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        return {"rc": None, "hung": True, "stdout": out, "stderr": err}
    return {"rc": proc.returncode, "hung": False, "seconds": time.monotonic() - t0,
            "stdout": out[-2000:], "stderr": err[-2000:]}


def job_kill_controller(mode: str) -> dict:
    tmp = Path(tempfile.mkdtemp())
    cfg = write_config(tmp)
    link = gcs()
    ctl = start("controller", cfg, mode)
    # as `run` starts them: the simulator knows the controller's process
    sim = start("sim", cfg, mode, "--summary", str(tmp / "sim.json"),
                "--controller-pid", str(ctl.pid))
    seen_ms = wait_for_sim_time(link, 1500)
    ctl.send_signal(signal.SIGKILL)
    killed = time.monotonic()
    sim_end = finish(sim, 120)
    ctl_end = finish(ctl, 10)
    summary = json.loads((tmp / "sim.json").read_text()) if (tmp / "sim.json").exists() else None
    return {"seen_ms": seen_ms, "sim": sim_end, "controller": ctl_end | {"pid": ctl.pid},
            "summary": summary, "sim_exit_after_kill_s": time.monotonic() - killed}


def job_kill_simulator(mode: str) -> dict:
    tmp = Path(tempfile.mkdtemp())
    cfg = write_config(tmp)
    link = gcs()
    ctl = start("controller", cfg, mode)
    sim = start("sim", cfg, mode)
    wait_for_sim_time(link, 1000)
    sim.send_signal(signal.SIGKILL)
    killed = time.monotonic()
    ctl_end = finish(ctl, 30)
    sim_end = finish(sim, 10)
    return {"controller": ctl_end, "sim": sim_end,
            "controller_exit_after_kill_s": time.monotonic() - killed}


def job_gcs(mode: str, *faults: str) -> dict:
    """Record what a ground station sees over a whole run, with the run's ground truth
    (each message with its sequence number, each HEARTBEAT with pymavlink's mode name);
    the ground station asks for the parameters at the first HEARTBEAT. `faults`: --fault
    options of both processes."""
    tmp = Path(tempfile.mkdtemp())
    cfg = write_config(tmp)
    link = gcs()
    fault_args = [a for f in faults for a in ("--fault", f)]
    ctl = start("controller", cfg, mode, *fault_args)
    sim = start("sim", cfg, mode, "--trace", str(tmp / "trace.npz"),
                "--summary", str(tmp / "sim.json"), *fault_args)
    seen = []
    asked = False
    while sim.poll() is None:
        m = link.recv_match(blocking=True, timeout=0.5)
        if m is not None and m.get_type() != "BAD_DATA":
            fields = m.to_dict()
            seen.append({"type": m.get_type(), "wall": time.monotonic(),
                         "src": [m.get_srcSystem(), m.get_srcComponent()],
                         "seq": m.get_seq(),
                         **({"mode": mavutil.mode_string_v10(m)}
                            if m.get_type() == "HEARTBEAT" else {}),
                         **{k: fields[k] for k in fields if k in (
                             "time_boot_ms", "roll", "pitch", "yaw", "x", "y", "z",
                             "base_mode", "custom_mode", "param_id", "param_value",
                             "param_index", "param_count")}})
            if m.get_type() == "HEARTBEAT" and not asked:
                link.mav.param_request_list_send(m.get_srcSystem(), m.get_srcComponent())
                asked = True
    sim_end, ctl_end = finish(sim, 60), finish(ctl, 15)
    summary = json.loads((tmp / "sim.json").read_text()) if (tmp / "sim.json").exists() else None
    return {"messages": seen, "trace": str(tmp / "trace.npz"), "sim": sim_end,
            "controller": ctl_end, "mavlink_version": link.WIRE_PROTOCOL_VERSION,
            "summary": summary}


def job_instances(mode: str) -> dict:
    """Two SITL pairs side by side (--instance 0 and 1), then instance 0 alone."""
    tmp = Path(tempfile.mkdtemp())
    cfg = write_config(tmp)
    runs = {}
    procs = {n: subprocess.Popen([*PY, "run", "--config", str(cfg), "--mode", mode,
                                  "--instance", str(n), "--quiet", "--summary",
                                  str(tmp / f"i{n}.json")],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for n in (0, 1)}
    for n, p in procs.items():
        runs[f"pair{n}"] = finish(p, 300)
    solo = subprocess.Popen([*PY, "run", "--config", str(cfg), "--mode", mode, "--quiet",
                             "--summary", str(tmp / "solo.json")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    runs["solo"] = finish(solo, 300)
    return {"runs": runs, "summaries": {name: json.loads((tmp / f"{name}.json").read_text())
                                        for name in ("i0", "i1", "solo")
                                        if (tmp / f"{name}.json").exists()}}


def job_paused_controller_lockstep(mode: str, pause_s: str, lost_after_s: str) -> dict:
    """A lockstep pair as `run` starts it (the simulator knows the controller's process);
    the controller stopped (SIGSTOP) for `pause_s` of wall time once the flight is under
    way, then resumed. `lost_after_s`: [wire] lockstep_lost_after_s."""
    tmp = Path(tempfile.mkdtemp())
    cfg = write_config(tmp, lockstep_lost_after_s=float(lost_after_s))
    link = gcs()
    ctl = start("controller", cfg, mode)
    sim = start("sim", cfg, mode, "--summary", str(tmp / "sim.json"), "--trace",
                str(tmp / "trace.npz"), "--controller-pid", str(ctl.pid))
    wait_for_sim_time(link, 1000)
    ctl.send_signal(signal.SIGSTOP)
    time.sleep(float(pause_s))
    ctl.send_signal(signal.SIGCONT)
    sim_end, ctl_end = finish(sim, 120), finish(ctl, 30)
    summary = json.loads((tmp / "sim.json").read_text()) if (tmp / "sim.json").exists() else None
    trace = tmp / "trace.npz"
    return {"sim": sim_end, "controller": ctl_end, "summary": summary,
            "trace": str(trace) if trace.exists() else None}


def job_python_can_peers(mode: str) -> dict:
    """Our multicast joint-bus node and python-can's own udp_multicast bus on one group:
    each hears every frame the other sends (ours as Frames, python-can's as Messages), and
    a datagram that is no frame is counted unreadable."""
    import socket

    import can

    from quadarm_iface.joint_bus import Frame, new_bus_counts
    from quadarm_sitl.wire.links import MulticastJointBus

    group, port = "239.74.163.99", 43199
    ours = MulticastJointBus(group, port)
    theirs = can.Bus(interface="udp_multicast", channel=group, port=port)
    try:
        sent_by_them = [can.Message(arbitration_id=0x120 + i, data=bytes([i] * 8),
                                    is_extended_id=False) for i in range(3)]
        sent_by_us = [Frame(0x110 + i, bytes([7 - i] * 8)) for i in range(3)]
        for m in sent_by_them:
            theirs.send(m)
        for f in sent_by_us:
            ours.send(f)
        junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        junk.sendto(b"not msgpack", (group, port))
        junk.close()
        time.sleep(0.2)
        counts = new_bus_counts()
        heard = [(f.arbitration_id, bytes(f.data)) for f in ours.recv_frames(counts)]
        heard_by_them = []
        for _ in range(10):               # its own three and ours, and the junk
            try:
                m = theirs.recv(timeout=0.05)
            except can.CanOperationError:
                continue
            if m is not None:
                heard_by_them.append((m.arbitration_id, bytes(m.data)))
    finally:
        ours.shutdown()
        theirs.shutdown()
    expect_them = [(m.arbitration_id, bytes(m.data)) for m in sent_by_them]
    expect_us = [(f.arbitration_id, f.data) for f in sent_by_us]
    hexed = lambda frames: [[i, d.hex()] for i, d in frames]      # noqa: E731
    return {"python_can_sent": hexed(expect_them),
            "ours_heard": hexed(f for f in heard if f in expect_them),
            "ours_sent": hexed(expect_us),
            "python_can_heard": hexed(f for f in heard_by_them if f in expect_us),
            "unreadable": counts["unreadable"]}


if __name__ == "__main__":
    job, mode = sys.argv[1], (sys.argv[2] if len(sys.argv) > 2 else "lockstep")
    result = globals()[f"job_{job}"](mode, *sys.argv[3:])
    print(json.dumps(result, default=str))
