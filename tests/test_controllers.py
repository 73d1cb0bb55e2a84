"""Your controller in the loop: the contract, `--controller`, one tick loop.

A controller written from docs/controllers.md alone (the page's own code, written to a
fresh file outside the repository) flies a hover and the paper task in process and in
lockstep over the wire, and the two flights agree as the paper controller's do; the
example controller flies over the wire in lockstep and in real time."""

import hashlib
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from netns import have_netns
from quadarm_iface.controller import Controller, Rates
from quadarm_iface.telemetry import INTERNALS_LAYOUT
from quadarm_sitl.config import load_run_config
from quadarm_sitl.flight.controllers import build_controller, rates_of
from quadarm_sitl.flightlog.reader import read_log
from realtime_pace import PaceProbe, skip_if_the_machine_lags

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "hover_pd.py"
CLI = [sys.executable, "-m", "quadarm_sitl.cli"]
needs_netns = pytest.mark.skipif(not have_netns(), reason="no private network namespace here")

HOVER = '''name = "hover_test"
duration_s = 6.0
[initial]
p_world_m = [0.0, 0.0, 0.0]
euler_zyx_rad = [0.0, 0.0, 0.0]
q_joint_rad = [-1.5707963267948966, -1.5707963267948966, 1.5707963267948966, 0.0, 0.0]
[trajectory]
type = "helix"
time_law = "quintic"
start_s = 0.0
move_duration_s = 1.0
radius_m = 0.0
pitch_m_per_turn = 0.0
turns = 0.0
ee_euler_change_rad = [0.0, 0.0, 0.0]
'''


def controller_from_the_docs(folder: Path) -> Path:
    """The one Python block of docs/controllers.md, as a user would save it."""
    code = re.findall(r"```python\n(.*?)```", (REPO / "docs" / "controllers.md").read_text(), re.S)
    assert len(code) == 1
    path = folder / "my_hover.py"
    path.write_text(code[0])
    return path


def fly(tmp_path, name, *args, expect=(0, 1)):
    summary, trace = tmp_path / f"{name}.json", tmp_path / f"{name}.npz"
    proc = subprocess.run([*CLI, "run", "--quiet", "--no-log", "--summary", str(summary),
                           "--trace", str(trace), *args],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode in expect, proc.stdout + proc.stderr
    return json.loads(summary.read_text()), np.load(trace)["ee"], proc


@needs_netns
@pytest.mark.parametrize("scenario", ["hover", "builtin:paper_helix"])
def test_a_controller_written_from_the_docs_flies_alike_in_process_and_in_lockstep(
        tmp_path, scenario):
    controller = controller_from_the_docs(tmp_path)
    if scenario == "hover":
        (tmp_path / "hover.toml").write_text(HOVER)
        scenario = str(tmp_path / "hover.toml")
    spec = f"{controller}:MyHover"
    inproc, ee_inproc, _ = fly(tmp_path, "inproc", "--transport", "inproc",
                               "--controller", spec, "--scenario", scenario)
    wire, ee_wire, _ = fly(tmp_path, "wire", "--controller", spec, "--scenario", scenario)
    assert wire["wire"]["lockstep"]["ticks"] > 0
    assert (wire["stable"], wire["diverged_at_s"]) == (inproc["stable"], inproc["diverged_at_s"])
    assert ee_wire.shape == ee_inproc.shape
    assert np.max(np.abs(ee_wire[:, 1:4] - ee_inproc[:, 1:4])) < 1e-5       # m
    assert np.max(np.abs(ee_wire[:, 4:7] - ee_inproc[:, 4:7])) < 1e-4       # rad
    if scenario.endswith("hover.toml"):
        assert inproc["stable"] and inproc["ee_pos_err_max_m"] < 0.05
        assert inproc["ik_pos_err_max_m"] is None                # no internals: no CLIK error


@needs_netns
@pytest.mark.parametrize("mode", ["lockstep", pytest.param("realtime", marks=pytest.mark.realtime)])
def test_the_example_controller_flies_over_the_wire(tmp_path, mode):
    with PaceProbe() as probe:
        summary, _ee, proc = fly(tmp_path, mode, "--controller", f"{EXAMPLE}:HoverPD",
                                 "--scenario", "builtin:short_hop", "--mode", mode)
    with skip_if_the_machine_lags(summary if mode == "realtime" else None, probe):
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert summary["stable"] and summary["failsafe"] is None
        assert summary["ee_pos_err_max_m"] < 0.25
        assert summary["wire"]["controller"]["steps"] > 900


def controller_in_two_files(folder: Path) -> Path:
    """myctrl.py:HoldHover, the docs' MyHover imported from my_hover.py beside it; its
    step imports trim.py, beside them too, as it flies."""
    controller_from_the_docs(folder)
    (folder / "trim.py").write_text("THRUST_SCALE = 1.0\n")
    path = folder / "myctrl.py"
    path.write_text(
        "from my_hover import MyHover\n"
        "from quadarm_iface.types import Commands\n\n\n"
        "class HoldHover(MyHover):\n"
        "    def step(self, t_s, meas):\n"
        "        from trim import THRUST_SCALE\n"
        "        cmd = super().step(t_s, meas)\n"
        "        return Commands(cmd.rotor_thrust_n * THRUST_SCALE, cmd.joint_torque_nm)\n")
    return path


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("transport", ["inproc", pytest.param("wire", marks=needs_netns)])
def test_a_controller_in_two_files_flies_from_another_folder_and_both_are_recorded(
        tmp_path, transport):
    """Its folder is on the import path as it loads and as it flies (in process, and in
    the controller process of a lockstep run); the summary and the log record the hashes
    of the modules it imports from there beside its own."""
    folder, elsewhere = tmp_path / "ctl", tmp_path / "elsewhere"
    folder.mkdir()
    elsewhere.mkdir()
    controller = controller_in_two_files(folder)
    (tmp_path / "hover.toml").write_text(HOVER)
    summary_path, log = tmp_path / "summary.json", tmp_path / "flight.mcap"
    proc = subprocess.run([*CLI, "run", "--transport", transport, "--quiet",
                           "--controller", f"{controller}:HoldHover",
                           "--scenario", str(tmp_path / "hover.toml"),
                           "--summary", str(summary_path), "--log", str(log)],
                          capture_output=True, text=True, timeout=600, cwd=elsewhere)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads(summary_path.read_text())
    assert summary["controller_failed"] is None and summary["stable"]
    ref = summary["config"]["controller"]
    assert (ref["file"], ref["sha256"]) == (str(controller), _sha256(controller))
    beside = folder.resolve()
    assert ref["modules"] == [
        {"name": name, "file": str(beside / f"{name}.py"), "sha256": _sha256(beside / f"{name}.py")}
        for name in ("my_hover", "trim")]
    assert read_log(log).config["controller"] == ref
    if transport == "wire":
        assert summary["wire"]["controller"]["steps"] == summary["wire"]["lockstep"]["ticks"]


@pytest.mark.parametrize("spec, message", [
    ("nowhere.py:X", "no such file"),
    ("json:NoSuchClass", "json has no NoSuchClass"),
    ("json:JSONDecodeError", "not a class with a step"),
    ("no_such_module_xyz:C", "cannot import no_such_module_xyz"),
    ("justaname", "expected MODULE:CLASS"),
])
def test_a_bad_controller_is_a_one_line_error_before_anything_starts(tmp_path, spec, message):
    for transport in ("inproc", "wire"):
        proc = subprocess.run([*CLI, "run", "--transport", transport, "--controller", spec,
                               "--scenario", "builtin:short_hop", "--no-log"],
                              capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "--controller" in lines[0] and message in lines[0], lines


def test_a_controller_whose_constructor_fails_names_it(tmp_path):
    (tmp_path / "broken.py").write_text(
        "class Broken:\n    def __init__(self, vehicle, rates, reference):\n"
        "        raise ValueError('no gains')\n    def step(self, t_s, meas):\n        pass\n")
    proc = subprocess.run([*CLI, "run", "--transport", "inproc", "--controller",
                           "broken.py:Broken", "--no-log"],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 2 and "ValueError: no gains" in proc.stderr


def test_the_paper_controller_keeps_the_contract():
    cfg = load_run_config(overrides={"scenario": "builtin:short_hop"})
    ctl = build_controller(cfg)
    assert isinstance(ctl, Controller)
    assert rates_of(cfg) == Rates(250.0, 25.0, 250.0)
    assert ctl.internals() is None                   # nothing computed yet
    from quadarm_sitl.flight.inputs import flight_start
    plant, sensors, _ = flight_start(cfg)
    meas, _, _ = sensors.sample(0, plant.truth())
    cmd = ctl.step(0.0, meas)
    assert cmd.rotor_thrust_n.shape == (4,) and cmd.joint_torque_nm.shape == (5,)
    assert set(ctl.internals()) == {name for name, _n in INTERNALS_LAYOUT}


def test_a_controller_that_raises_ends_its_flight_through_the_failsafe(tmp_path):
    (tmp_path / "boom.py").write_text(
        "class Boom:\n    def __init__(self, vehicle, rates, reference):\n        pass\n"
        "    def step(self, t_s, meas):\n        raise ZeroDivisionError(f'at {t_s}')\n")
    summary, _ee, proc = fly(tmp_path, "boom", "--transport", "inproc",
                             "--controller", "boom.py:Boom", "--scenario", "builtin:short_hop",
                             expect=(4,))
    assert proc.returncode == 4
    assert summary["failsafe"]["reason"] == ("the controller raised ZeroDivisionError: at 0.0 "
                                             "(boom.py:5, in step)")
    assert summary["divergence_reason"].startswith("failsafe: the controller raised")
    assert summary["sim_time_s"] == pytest.approx(0.5, abs=0.01)     # failsafe_hold_s
