"""The docs say what the code does: docs/scenarios.md's start pose of the built-in
scenarios against their files, and the README's table of the summary's keys against the
keys of real summaries (an in-process flight, and a wire flight for the keys only wire
runs have)."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from netns import have_netns
from quadarm_sitl.config.files import BUILTIN, BUILTIN_SCENARIOS

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "quadarm_sitl.cli"]
HOP = ["--scenario", "builtin:short_hop", "--no-log", "--quiet"]
WIRE_ONLY = "wire runs only"


def _vector(text: str) -> list[float]:
    """"[-pi/2, 0, pi/2]" as numbers."""
    return [eval(v, {"__builtins__": {}}, {"pi": math.pi})             # noqa: S307
            for v in text.strip("[]").split(",")]


def _start_pose_paragraph() -> str:
    text = (ROOT / "docs" / "scenarios.md").read_text()
    start = text.index("The built-in scenarios start level at the origin")
    return text[start:text.index("\n\n", start)]


def _documented_start_poses() -> tuple[dict, list[float], dict[str, list[float]]]:
    """(the pose every built-in starts from: p_world_m and euler_zyx_rad, the default
    q_joint_rad, {built-in: its own q_joint_rad}), as the paragraph says them: each
    `q_joint_rad = [...]` after the first is that of the built-ins named before it."""
    para = " ".join(_start_pose_paragraph().split())
    pose = {k: _vector(v) for k, v in re.findall(r"`(p_world_m|euler_zyx_rad) = (\[[^\]]*\])`",
                                                 para)}
    joints = list(re.finditer(r"`q_joint_rad = (\[[^\]]*\])`", para))
    assert joints, para
    own = {}
    for before, q in zip(joints, joints[1:]):
        between = para[before.end():q.start()]
        for name in re.findall(r"`(\w+)`", between):
            if name in BUILTIN_SCENARIOS:
                own[name] = _vector(q.group(1))
    return pose, _vector(joints[0].group(1)), own


def test_the_documented_start_pose_is_each_builtins():
    pose, default_q, own = _documented_start_poses()
    assert set(pose) == {"p_world_m", "euler_zyx_rad"}
    for name in BUILTIN_SCENARIOS:
        initial = tomllib.loads(BUILTIN[name].read_text())["initial"]
        for key, value in pose.items():
            assert initial[key] == pytest.approx(value, abs=1e-12), (name, key)
        assert initial["q_joint_rad"] == pytest.approx(own.get(name, default_q), abs=1e-12), name


def _readme_summary_keys() -> list[tuple[str, bool]]:
    """The README's table of the summary's keys: (key, for wire runs only), in order."""
    text = (ROOT / "README.md").read_text()
    table = text[text.index("The summary JSON"):].split("\n\n")[1]
    rows = re.findall(r"^\| `(\w+)` \| (.*) \|$", table, re.M)
    assert rows, table
    return [(key, what.startswith(WIRE_ONLY)) for key, what in rows]


def _summary_keys(tmp_path: Path, transport: str) -> list[str]:
    path = tmp_path / f"{transport}.json"
    proc = subprocess.run([*CLI, "run", "--transport", transport, *HOP, "--summary", str(path)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return list(json.loads(path.read_text()))


def test_the_readme_lists_the_keys_of_an_in_process_summary(tmp_path):
    documented = [key for key, wire_only in _readme_summary_keys() if not wire_only]
    assert documented == _summary_keys(tmp_path, "inproc")


@pytest.mark.slow
@pytest.mark.netns
@pytest.mark.skipif(not have_netns(), reason="the wire run needs a private network "
                    "namespace (unshare -rn)")
def test_the_readme_lists_the_keys_of_a_wire_summary(tmp_path):
    """With the test above: the rows marked for wire runs only are the keys a wire
    summary has and an in-process one has not."""
    assert [key for key, _w in _readme_summary_keys()] == _summary_keys(tmp_path, "wire")
