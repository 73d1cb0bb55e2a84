"""The docs say what the code does: docs/scenarios.md's start pose of the built-in
scenarios against their files."""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import pytest

from quadarm_sitl.config.files import BUILTIN, BUILTIN_SCENARIOS

ROOT = Path(__file__).resolve().parents[1]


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
