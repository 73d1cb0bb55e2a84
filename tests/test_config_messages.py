"""A catalogue of bad configuration files, one message each: every message is one line
that names the file and the field, shows values as the file has them (no numpy repr),
and is a ConfigError (the CLI's one line and exit status 2, never a traceback). Run,
scenario, vehicle, gains and sweep files through their loaders; a few through the CLI.
Nothing flies."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
import tomli_w

from quadarm_sim.tomlcheck import ConfigError, load_toml
from quadarm_sim.vehicle import DEFAULT_VEHICLE_TOML
from quadarm_sitl.config import BUILTIN, load_gains, load_run_config, load_scenario
from quadarm_sitl.sweeps.spec import load_sweep

BAD = "bad.toml"
HOVER = """name = "hover"
duration_s = 2.0
[initial]
p_world_m = [0.0, 0.0, 1.0]
euler_zyx_rad = [0.0, 0.0, 0.0]
q_joint_rad = [0.0, 0.0, 0.0, 0.0, 0.0]
[trajectory]
type = "hover"
"""
HOP_SWEEP = '[base]\nscenario = "builtin:short_hop"\n[axes]\n'
SURFACE = """[surface]
point_world_m = [0.0, 0.0, 0.0]
normal_world = [0.0, 0.0, 1.0]
stiffness_n_m = 1000.0
"""


def hop_with(old: str, new: str) -> str:
    """The built-in short_hop scenario with one line changed."""
    return _replaced(BUILTIN["short_hop"].read_text(), old, new)


def vehicle_with(old: str, new: str) -> str:
    """The paper's vehicle file with one line changed."""
    return _replaced(DEFAULT_VEHICLE_TOML.read_text(), old, new)


def gains_with(extra: str = "", drop: str = "") -> str:
    """A gains file of one profile, `default` (the built-in one's values), without the key
    `drop` and with the lines `extra` added at its end."""
    profile = {k: v for k, v in vars(load_gains("default")).items() if k != drop}
    return tomli_w.dumps({"default": profile}) + extra


def _replaced(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


# (kind, the bad file's text, the start of its message: the file and the field). A vehicle,
# gains or conditions file is named by a run file.
CATALOGUE = [
    # values as the file has them
    ("scenario", HOVER + SURFACE.replace("[0.0, 0.0, 1.0]", "[0, 0, 0]"),
     "bad.toml: scenario.surface.normal_world: must be a non-zero vector, got [0, 0, 0]"),
    ("scenario", hop_with("turns = 0.25", "turns = 0.25\naxis_world = [0, 0, 0]"),
     "bad.toml: scenario.trajectory.axis_world: must be a non-zero vector, got [0, 0, 0]"),
    ("scenario", hop_with("turns = 0.25", "turns = 0.25\nstart_direction_world = [1, 0, 1]"),
     "bad.toml: scenario.trajectory.start_direction_world: [1, 0, 1] must be perpendicular "
     "to scenario.trajectory.axis_world [0.0, 0.0, 1.0]"),
    ("scenario", HOVER + "[wind]\nmean_world_m_s = [40, 40, 0]\n",
     "bad.toml: scenario.wind.mean_world_m_s: [40, 40, 0] is faster than 50 m/s"),
    ("scenario", HOVER.replace("duration_s = 2.0", "duration_s = -2"),
     "bad.toml: scenario.duration_s: -2 out of range (0.0, 100000.0]"),
    ("vehicle", vehicle_with("mass_kg = 2.0", "mass_kg = -1"),
     "bad.toml: vehicle.body.mass_kg: -1 out of range (0.0, inf]"),
    ("gains", gains_with("position_kp = -3\n", drop="position_kp"),
     "bad.toml: gains.default.position_kp: -3 out of range [0.0, 10000.0]"),
    ("run", "[wire]\nsim_port = 70000\n",
     "bad.toml: run.wire.sim_port: 70000 out of range [0, 65535]"),
    ("run", "[faults.sensor]\npose_dropout_s = [2, 1]\n",
     "bad.toml: run.faults.sensor.pose_dropout_s: [t0, t1] needs t1 > t0, got [2, 1]"),
    # a misspelt key or table: the name it most looks like
    ("scenario", HOVER + "[paylod]\nmass_kg = 0.2\n",
     "bad.toml: scenario: unknown field(s) scenario.paylod (did you mean scenario.payload?)"),
    ("scenario", HOVER + SURFACE.replace("[surface]", "[surfce]"),
     "bad.toml: scenario: unknown field(s) scenario.surfce (did you mean scenario.surface?)"),
    ("scenario", HOVER + "[[pushs]]\nat_s = 1.0\n",
     "bad.toml: scenario: unknown field(s) scenario.pushs (did you mean scenario.pushes?)"),
    ("scenario", HOVER + "[wind.gust]\nintensity_m_s = [1.0, 1.0, 1.0]\n",
     "bad.toml: scenario.wind: unknown field(s) scenario.wind.gust "
     "(did you mean scenario.wind.gusts?)"),
    ("scenario", HOVER + "[payload]\nmass_kg = 0.2\nposition_world_m = [0.0, 0.0, -0.6]\n"
                         "release = 1.0\n",
     "bad.toml: scenario.payload: unknown field(s) scenario.payload.release "
     "(did you mean scenario.payload.release_s?)"),
    ("vehicle", vehicle_with("[rotors]", "[rotors]\nmotor_time_constant = 0.01"),
     "bad.toml: vehicle.rotors: unknown field(s) vehicle.rotors.motor_time_constant "
     "(did you mean vehicle.rotors.motor_time_constant_up_s?)"),   # not the retired key
    ("vehicle", vehicle_with("[aero]", "[aeor]"),
     "bad.toml: vehicle: unknown field(s) vehicle.aeor (did you mean vehicle.aero?)"),
    ("run", 'scenario = "builtin:short_hop"\n[faults.udp]\nlos = 0.1\n',
     "bad.toml: run.faults.udp: unknown field(s) run.faults.udp.los "
     "(did you mean run.faults.udp.loss?)"),
    ("sweep", '[axis]\nseed = [1]\n',
     "bad.toml: sweep: unknown field(s) sweep.axis (did you mean sweep.axes?)"),
    ("run", "[divergance]\ntilt_rad = 1.0\n",
     "bad.toml: run: unknown field(s) run.divergance (did you mean run.divergence?)"),
    ("run", 'scenario = "builtin:shorthop"\n',
     "bad.toml: unknown builtin 'builtin:shorthop' (did you mean builtin:short_hop?)"),
    ("run", 'gains = "tabel2"\n',
     "builtin:gains: gains: no profile 'tabel2' (did you mean table2?)"),
    ("run", 'conditions = "idael"\n',
     "builtin:conditions: conditions: no entry 'idael' (did you mean ideal?)"),
    ("gains", gains_with("positon_kv = 1.0\n", drop="position_kv"),
     "bad.toml: gains.default.position_kv: missing (required); the file has "
     "gains.default.positon_kv: misspelt?"),
    # a key or table given twice: named, with its line
    ("run", "seed = 1\n[wire]\nsim_port = 14600\n# again\nsim_port = 14700\n",
     "bad.toml: not valid TOML: line 5: wire.sim_port is given twice"),
    ("run", "[wire]\nsim_port = 14600\n[divergence]\ntilt_rad = 1.0\n[wire]\n",
     "bad.toml: not valid TOML: line 5: [wire] is given twice"),
    ("scenario", HOVER + "[[pushes]]\nat_s = 1.0\nat_s = 2.0\n",
     "bad.toml: not valid TOML: line 11: pushes.at_s is given twice"),
    ("scenario", HOVER + "[duration_s]\nx = 1.0\n",
     "bad.toml: not valid TOML: line 9: [duration_s]: duration_s is a value, not a table"),
    ("vehicle", vehicle_with("mass_kg = 2.0", "mass_kg = 2.0\nmass_kg = 2.5"),
     "bad.toml: not valid TOML: line 9: body.mass_kg is given twice"),
    ("gains", gains_with("position_kp = 1.0\n"),
     f"bad.toml: not valid TOML: line {gains_with().count(chr(10)) + 1}: "
     "default.position_kp is given twice"),
    ("sweep", '[axes]\n"gains.position_kp" = [1.0]\n"gains.position_kp" = [2.0]\n',
     'bad.toml: not valid TOML: line 3: axes."gains.position_kp" is given twice'),
    # a sweep's error names the axis it comes from
    ("sweep", HOP_SWEEP + '"scenario.surface.stiffness_n_m" = [1000.0]\n',
     "bad.toml: sweep.axes.scenario.surface.stiffness_n_m = 1000.0: "
     "scenario.surface.point_world_m: missing (required) (builtin:short_hop has no [surface]"),
    ("sweep", HOP_SWEEP + '"scenario.duration_s" = [1.0]\n',
     "bad.toml: sweep.axes.scenario.duration_s = 1.0: scenario.trajectory.move_duration_s: "
     "3.0 out of range (0.0, 1.0]"),
    ("sweep", HOP_SWEEP + '"scenario.wind.gust.speed_m_s" = [2]\n',
     "bad.toml: sweep.axes.scenario.wind.gust.speed_m_s = 2: scenario.wind: unknown field(s) "
     "scenario.wind.gust (did you mean scenario.wind.gusts?)"),
    ("sweep", HOP_SWEEP + '"wire.sim_port" = [14600, 70000]\n',
     "bad.toml: sweep.axes: the flight wire.sim_port = 70000: run.wire.sim_port: 70000 out "
     "of range [0, 65535]"),
    ("sweep", HOP_SWEEP + 'scenario = ["nowhere.toml"]\n',
     "bad.toml: sweep.axes.scenario = 'nowhere.toml': cannot be read (No such file"),
    # types, choices and rules, one of each kind of file
    ("run", 'seed = "one"\n', "bad.toml: run.seed: must be an integer, got 'one'"),
    ("run", "[wire]\ntelemetry = 1\n",
     "bad.toml: run.wire.telemetry: must be true or false, got 1"),
    ("run", '[wire]\nworld_frame = "ned"\n',
     "bad.toml: run.wire.world_frame: 'ned' is not one of enu, nwu"),
    ("run", "plant_rate_hz = 300.0\n",
     "bad.toml: run.plant_rate_hz: 300.0 must be a whole multiple of the control rate"),
    ("scenario", HOVER.replace('type = "hover"', 'type = "helics"'),
     "bad.toml: scenario.trajectory.type: 'helics' is not one of hover, helix, waypoints"),
    ("scenario", HOVER.replace("q_joint_rad = [0.0, 0.0, 0.0, 0.0, 0.0]", "q_joint_rad = [0, 0]"),
     "bad.toml: scenario.initial.q_joint_rad: must be a list of 5 numbers, got [0, 0]"),
    ("scenario", HOVER.replace('type = "hover"', 'type = "waypoints"\nwaypoints = '
                               '[[1.0, 0, 0, 0, 0, 0, 0], [0.5, 0, 0, 0, 0, 0, 0]]'),
     "bad.toml: scenario.trajectory.waypoints.1: t_s 0.5 is not after the row before's 1"),
    ("vehicle", vehicle_with("[0.018, 0.0, 0.0,    0.0],", "[0.018, 0.0, 0.0],"),
     "bad.toml: vehicle.arm.dh.4: must be a list of 4 numbers, got [0.018, 0.0, 0.0]"),
    ("vehicle", vehicle_with("joint_torque_limit_nm = 0.15", "joint_torque_limit_nm = 1"),
     "bad.toml: vehicle.arm.joint_torque_limit_nm: 1.0 N m is beyond what the joint bus "
     "carries"),
    ("gains", gains_with(drop="clik_gain"),
     "bad.toml: gains.default.clik_gain: missing (required)"),
    ("gains", gains_with("clik_sigma_rate = 1\n", drop="clik_sigma_rate"),
     "bad.toml: gains.default.clik_sigma_rate: must be true or false, got 1"),
    ("conditions", "[paper]\ncontrol_rate_hz = 250.0\npose_rate_hz = 30.0\njoint_rate_hz = 250.0\n"
     "sensor_noise = true\ninertia_scale = 0.9\n",
     "bad.toml: conditions.paper.pose_rate_hz: must divide control_rate_hz (250.0 Hz) a whole "
     "number of times"),
    ("sweep", '[axes]\n"gains.position_kp" = {uniform = [2, 1]}\n',
     "bad.toml: sweep.axes.gains.position_kp.uniform: must be two numbers [lo, hi], lo <= hi, "
     "got [2, 1]"),
    ("sweep", "[axes]\nseed = []\n", "bad.toml: sweep.axes.seed: an empty list flies nothing"),
    ("sweep", '[sweep]\ntransport = "udp"\n[axes]\nseed = [1]\n',
     "bad.toml: sweep.transport: 'udp' is not one of inproc, wire"),
]


NAMED_BY_A_RUN_FILE = {"vehicle": "vehicle", "gains": "gains_file",
                       "conditions": "conditions_file"}


def write_files(kind: str, text: str) -> None:
    """bad.toml, and for a file a run file names, run.toml: the short hop with it."""
    Path(BAD).write_text(text)
    if kind in NAMED_BY_A_RUN_FILE:
        Path("run.toml").write_text(f'scenario = "builtin:short_hop"\n'
                                    f'{NAMED_BY_A_RUN_FILE[kind]} = "{BAD}"\n')


def _load(kind: str) -> None:
    if kind == "scenario":
        load_scenario(BAD)
    elif kind == "sweep":
        load_sweep(BAD)
    else:
        load_run_config("run.toml" if kind in NAMED_BY_A_RUN_FILE else BAD)


def assert_reads_well(message: str, start: str) -> None:
    assert message.startswith(start), message
    assert "\n" not in message, message
    assert not re.search(r"np\.|numpy|array\(|Traceback", message), message


@pytest.mark.parametrize("kind, text, start", CATALOGUE,
                         ids=[f"{kind}-{i}" for i, (kind, _t, _s) in enumerate(CATALOGUE)])
def test_a_bad_file_is_one_line_naming_the_field(kind, text, start):
    write_files(kind, text)
    with pytest.raises(ConfigError) as err:
        _load(kind)
    assert_reads_well(str(err.value), start)


CLI = [sys.executable, "-m", "quadarm_sitl.cli"]
RUN = ["run", "--transport", "inproc", "--quiet", "--no-log"]
# (the command line, the start of the message of the catalogue's case it loads)
CLI_CASES = [
    ([*RUN, "--config", BAD], "bad.toml: not valid TOML: line 5: wire.sim_port"),
    ([*RUN, "--scenario", BAD], "bad.toml: scenario: unknown field(s) scenario.paylod"),
    ([*RUN, "--scenario", BAD], "bad.toml: scenario.surface.normal_world"),
    ([*RUN, "--config", "run.toml"], "bad.toml: vehicle.body.mass_kg"),
    (["sweep", BAD, "--out", "out", "--quiet"],
     "bad.toml: sweep.axes.scenario.surface.stiffness_n_m"),
]


def _catalogued(start: str) -> tuple[str, str, str]:
    """The one catalogue case whose message starts with `start`."""
    (case,) = [c for c in CATALOGUE if c[2].startswith(start)]
    return case


@pytest.mark.parametrize("argv, start", CLI_CASES, ids=[s for _a, s in CLI_CASES])
def test_the_cli_prints_a_bad_files_message_on_one_line_and_exits_2(argv, start):
    kind, text, message = _catalogued(start)
    write_files(kind, text)
    proc = subprocess.run([*CLI, *argv], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr                 # no traceback, no second line
    assert lines[0].startswith("quadarm-sitl: configuration error: "), lines[0]
    assert_reads_well(lines[0].removeprefix("quadarm-sitl: configuration error: "), message)


@pytest.mark.parametrize("text, message", [
    ('x = [\n  1,\n  2]\nx = [\n  1,\n  2\n]\n', "line 7: x is given twice"),
    ('x = 1\n[a]\nb = [\n  [1, 2],\n  [3]\n]\nb = 2\n', "line 7: a.b is given twice"),
    ('d = """\n[x]\ny = 1\n"""\n[x]\ny = 1\ny = 2\n', "line 7: x.y is given twice"),
    ('a.b = 1\na.b.c = 2\n', "line 2: a.b.c: a.b is a value, not a table"),
    ('[[p]]\nx = 1\n[p]\n', "line 3: [p]: p is an array of tables ([[p]])"),
    ('x = {a = 1, a = 2}\n', "line 1: x: its inline table gives 'a' twice"),
    ('a = {b = 1}\na.c = 2\n',
     "line 2: a.c: a is an inline table or array, complete where it is written"),
    ('[a.b]\nx = 1\n[a]\nb.y = 2\n', "line 4: a.b.y: [a.b] is a table of its own"),
    ('x = = 1\n', "Invalid value (at line 1, column 5)"),      # not a key's: tomllib's words
])
def test_a_toml_error_names_the_key_given_twice(text, message):
    """Multi-line values (an array's rows, a string) are not taken for statements."""
    Path(BAD).write_text(text)
    with pytest.raises(ConfigError) as err:
        load_toml(BAD)
    assert_reads_well(str(err.value), f"{BAD}: not valid TOML: {message}")


@pytest.mark.parametrize("sweep, start", [
    (HOP_SWEEP + 'vehicle = ["paper", "v.toml"]\n',
     "bad.toml: sweep.axes: the flight vehicle = 'v.toml': v.toml: not valid TOML: line 2: "
     "x is given twice"),
    ('[base]\nscenario = "v.toml"\n[axes]\n"scenario.duration_s" = [2.0]\n',
     "v.toml: not valid TOML: line 2: x is given twice"),
])
def test_a_flights_error_names_the_file_the_sweep_gives_not_the_flights_copy(sweep, start):
    Path("v.toml").write_text("x = 1\nx = 2\n")
    Path(BAD).write_text(sweep)
    with pytest.raises(ConfigError) as err:
        load_sweep(BAD)
    assert_reads_well(str(err.value), start)
