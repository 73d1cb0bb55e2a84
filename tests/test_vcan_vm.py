"""A short lockstep flight over SocketCAN on a real vcan0, with both processes in a VM.

This kernel has no SocketCAN; tools/vm_run.sh boots a stock Debian kernel (which ships
vcan.ko) under QEMU's software emulation with virtme-ng, the host's root file system
shared read-only, and runs `quadarm-sitl run` there (`auto` picks socketcan on vcan0).
The flight is short_hop shrunk to 1 s (250 ticks, 1500 frames over vcan0): under
emulation each second of flight costs about 10 s of a core. Lockstep makes the flight
independent of the bus: it must equal the same flight flown here over udp_multicast,
metric for metric. Not bit for bit: the guest's CPU is QEMU's emulated one (AVX2, no
AVX-512), and the compiled libraries round differently on it in the last bit. Measured:
on short_hop the trajectories part at tick 1 by 1e-17 m and end 8e-16 m apart, the
metrics within 1e-15 relative. REL_TOL (1e-9) is far above that and far below what a
tick flown without its answer, or a frame lost or quantised differently, moves them
(in-process against the wire: 1e-5 m). About 100 s alone, most of it booting and
importing.
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

VM_RUN = Path(__file__).resolve().parents[1] / "tools" / "vm_run.sh"
SKIP = 77
METRICS = ("stable", "sim_time_s", "ee_pos_err_max_m", "ee_rot_err_max_rad",
           "ee_pos_err_final_m", "ee_rot_err_final_rad", "ik_pos_err_max_m",
           "ik_rot_err_max_rad", "rotor_thrust_min_n", "rotor_thrust_max_n",
           "joint_torque_max_nm")
REL_TOL = 1e-9
SHORT_HOP = Path(__file__).resolve().parents[1] / "quadarm_sitl" / "data" / "scenarios" / "short_hop.toml"


def one_second_hop(folder: Path) -> Path:
    """short_hop shrunk to 1 s (a 5 cm quarter helix), as a scenario file of the test's own."""
    text = SHORT_HOP.read_text()
    for old, new in (('name = "short_hop"', 'name = "hop_1s"'), ("duration_s = 4.0", "duration_s = 1.0"),
                     ("move_duration_s = 3.0", "move_duration_s = 1.0"),
                     ("radius_m = 0.3", "radius_m = 0.05"),
                     ("pitch_m_per_turn = 0.4", "pitch_m_per_turn = 0.1"),
                     ("ee_euler_change_rad = [0.2, 0.1, 0.1]",
                      "ee_euler_change_rad = [0.05, 0.02, 0.02]")):
        assert old in text, old
        text = text.replace(old, new)
    path = folder / "hop_1s.toml"
    path.write_text(text)
    return path


def test_lockstep_flight_over_socketcan_vcan0_in_a_vm(tmp_path):
    check = subprocess.run([str(VM_RUN), "--check"], capture_output=True, text=True, timeout=60)
    if check.returncode == SKIP:
        pytest.skip(f"no VM can be started here: {check.stderr.strip() or check.stdout.strip()}")
    assert check.returncode == 0, check.stderr
    scenario = str(one_second_hop(tmp_path))
    vm_summary = tmp_path / "vm.json"
    vm = subprocess.run([str(VM_RUN), "--rwdir", str(tmp_path), "--", "python3", "-m",
                         "quadarm_sitl.cli", "run", "--scenario", scenario, "--quiet",
                         "--summary", str(vm_summary), "--log", str(tmp_path / "vm.mcap")],
                        capture_output=True, text=True, timeout=1200, stdin=subprocess.DEVNULL)
    if vm.returncode == SKIP:
        pytest.skip(f"the VM did not start: {vm.stderr.strip()[-500:]}")
    assert vm.returncode == 0, vm.stdout[-3000:] + vm.stderr[-3000:]
    in_vm = json.loads(vm_summary.read_text())
    assert (tmp_path / "vm.mcap").stat().st_size > 0       # the guest logged the flight
    assert in_vm["wire"]["can_interface"] == "socketcan"
    assert in_vm["stable"] and in_vm["wire"]["lockstep"]["ticks"] == 250
    for stream in ("can_joint_state", "can_joint_torque"):
        assert in_vm["wire"][stream]["malformed"] == 0

    host_summary = tmp_path / "host.json"
    host = subprocess.run([sys.executable, "-m", "quadarm_sitl.cli", "run", "--scenario",
                           scenario, "--quiet", "--summary", str(host_summary)],
                          capture_output=True, text=True, timeout=300)
    assert host.returncode == 0, host.stderr
    on_host = json.loads(host_summary.read_text())
    assert on_host["wire"]["can_interface"] == "udp_multicast"
    for key in METRICS:
        assert in_vm[key] == pytest.approx(on_host[key], rel=REL_TOL, abs=1e-15), key
