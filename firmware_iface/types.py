"""What the firmware receives from the vehicle and what it sends back, in SI units.

These are the in-memory form of the wire's content: the in-process transport passes
them directly; the wire encodes them into MAVLink messages and CAN frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Measurements:
    """The latest sensor values the firmware holds at time t_s (each held since its sample).

    The stamps are the sample times (the sim clock), as a MAVLink `time_boot_ms` or a
    joint-bus tick counter carries them: a changed stamp is a new sample.
    """
    t_s: float
    pose_stamp_s: float            # when p_world_m and euler_zyx_rad were sampled
    p_world_m: np.ndarray          # vehicle CoM position, world z-up (3)
    euler_zyx_rad: np.ndarray      # vehicle attitude [psi, theta, phi] (3)
    joint_stamp_s: float           # when q_joint_rad was sampled
    q_joint_rad: np.ndarray        # arm joint positions (5)


@dataclass(frozen=True)
class Commands:
    """Actuator setpoints: rotor thrusts (eq. 15 numbering) and arm joint torques."""
    rotor_thrust_n: np.ndarray     # (4)
    joint_torque_nm: np.ndarray    # (5)
