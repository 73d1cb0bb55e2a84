"""User controllers that fail at t >= 0.2 s, each in one way: the example controller
(examples/hover_pd.py) until then. Flown by tests/test_one_verdict.py on every path."""

import importlib.util
from pathlib import Path

import numpy as np

from quadarm_iface.types import Commands

_spec = importlib.util.spec_from_file_location(
    "hover_pd_example", Path(__file__).resolve().parents[1] / "examples" / "hover_pd.py")
_example = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_example)

FAILS_AT_S = 0.2


class _FailsLater:
    def __init__(self, vehicle, rates, reference):
        self.inner = _example.HoverPD(vehicle, rates, reference)

    def step(self, t_s, meas):
        cmd = self.inner.step(t_s, meas)
        return cmd if t_s < FAILS_AT_S - 1e-9 else self.failing(cmd)


class NanTorque(_FailsLater):
    def failing(self, cmd):
        tau = cmd.joint_torque_nm.copy()
        tau[2] = np.nan
        return Commands(cmd.rotor_thrust_n, tau)


class ThreeThrusts(_FailsLater):
    def failing(self, cmd):
        return Commands(cmd.rotor_thrust_n[:3], cmd.joint_torque_nm)


class ATuple(_FailsLater):
    def failing(self, cmd):
        return cmd.rotor_thrust_n, cmd.joint_torque_nm


class Raises(_FailsLater):
    def failing(self, cmd):
        return 1 / 0


class Overdrive(_FailsLater):
    """From FAILS_AT_S on, 150 N on every rotor: beyond the paper vehicle's +-100 N."""
    def failing(self, cmd):
        return Commands(np.full(4, 150.0), cmd.joint_torque_nm)
