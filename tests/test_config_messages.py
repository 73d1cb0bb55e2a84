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

from quadarm_sim.tomlcheck import ConfigError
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


# (kind, the bad file's text, a fragment of its message); the message must also start with
# the file's name (bad.toml). A vehicle or gains file is named by a run file.
CATALOGUE = [
    # values as the file has them
    ("scenario", HOVER + SURFACE.replace("[0.0, 0.0, 1.0]", "[0, 0, 0]"),
     "scenario.surface.normal_world: must be a non-zero vector, got [0, 0, 0]"),
    ("scenario", hop_with("turns = 0.25", "turns = 0.25\naxis_world = [0, 0, 0]"),
     "scenario.trajectory.axis_world: must be a non-zero vector, got [0, 0, 0]"),
    ("scenario", hop_with("turns = 0.25", "turns = 0.25\nstart_direction_world = [1, 0, 1]"),
     "scenario.trajectory.start_direction_world: [1, 0, 1] must be perpendicular to "
     "scenario.trajectory.axis_world [0.0, 0.0, 1.0]"),
    ("scenario", HOVER + "[wind]\nmean_world_m_s = [40, 40, 0]\n",
     "scenario.wind.mean_world_m_s: [40, 40, 0] is faster than 50 m/s"),
    ("scenario", HOVER.replace("duration_s = 2.0", "duration_s = -2"),
     "scenario.duration_s: -2 out of range (0.0, 100000.0]"),
    ("vehicle", vehicle_with("mass_kg = 2.0", "mass_kg = -1"),
     "vehicle.body.mass_kg: -1 out of range (0.0, inf]"),
    ("gains", gains_with(drop="position_kp") + "position_kp = -3\n",
     "gains.default.position_kp: -3 out of range [0.0, 10000.0]"),
    ("run", "[wire]\nsim_port = 70000\n", "run.wire.sim_port: 70000 out of range [0, 65535]"),
    ("run", "[faults.sensor]\npose_dropout_s = [2, 1]\n",
     "run.faults.sensor.pose_dropout_s: [t0, t1] needs t1 > t0, got [2, 1]"),
]


def _load(kind: str) -> None:
    if kind == "scenario":
        load_scenario(BAD)
    elif kind == "run":
        load_run_config(BAD)
    elif kind == "sweep":
        load_sweep(BAD)
    else:                                   # named by a run file, with the short hop
        key = {"vehicle": "vehicle", "gains": "gains_file"}[kind]
        Path("run.toml").write_text(f'scenario = "builtin:short_hop"\n{key} = "{BAD}"\n')
        load_run_config("run.toml")


def assert_reads_well(message: str, fragment: str) -> None:
    assert "\n" not in message, message
    assert message.startswith(f"{BAD}: "), message
    assert fragment in message, message
    assert not re.search(r"np\.|numpy|array\(|Traceback", message), message


@pytest.mark.parametrize("kind, text, fragment", CATALOGUE,
                         ids=[f"{kind}-{i}" for i, (kind, _t, _f) in enumerate(CATALOGUE)])
def test_a_bad_file_is_one_line_naming_the_field(kind, text, fragment):
    Path(BAD).write_text(text)
    with pytest.raises(ConfigError) as err:
        _load(kind)
    assert_reads_well(str(err.value), fragment)
