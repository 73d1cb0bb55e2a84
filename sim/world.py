"""The world around the plant: wind and drag, a payload at the EE, a surface, pushes.

A scenario's `[wind]`, `[payload]`, `[surface]` and `[[pushes]]` (docs/scenarios.md) make a
`WorldSpec`; a scenario with none of them has an empty one and the plant flies exactly the
paper's model (no `World` is made: nothing costs a thing). Otherwise the plant asks the
world, at each of its RK4 stages, for the generalized forces it adds to the rotors' and
the joints' (`generalized_force`); `state` is what it does over the step (logged).

Once per plant step, `begin_step` advances the wind's gusts (their own random stream from
the run's seed), takes which pushes act, and puts on or takes off the payload. The payload
sits at its place until its grasp time; at the first step from then the grasp is tried,
once, against the EE point at the step's start: within the payload's tolerance it takes,
and the payload's point mass (and inertia) is added to the last link's inertia in the
plant's model until the release (Pinocchio's ABA then carries it); out of it the grasp is
missed and the plant flies on without the payload. Deterministic: the same seed gives the
same world, bit for bit.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from .aero import Drag
from .contact import contact_force, penetration
from .vehicle import VehicleParams
from .wind import Wind
from .world_spec import (GRASP_MISSED, GRASP_PENDING, GRASPED, NO_PAYLOAD, Payload,
                         WorldSpec)

WIND_STREAM = 2       # the run's seed's third random stream (the sensors have the first two)


class WorldState(NamedTuple):
    """What the world does over the plant step that starts at t_s (world frame z-up), for
    the log and the metrics."""
    t_s: float
    wind_world_m_s: np.ndarray
    drag_body: np.ndarray              # [force; torque] on the vehicle, body frame
    contact_force_world_n: np.ndarray
    penetration_m: float               # > 0 in contact (0 without a surface)
    ee_v_world_m_s: np.ndarray         # the EE point's velocity (zeros without a surface)
    push_vehicle_world: np.ndarray     # [force; torque] acting on the vehicle now
    push_ee_world: np.ndarray          # [force; torque] acting on the EE now
    payload_held: bool
    payload_mass_kg: float             # held now (0 when not)
    payload_grasp: str                 # none, pending, grasped, missed (world_spec)
    payload_grasp_distance_m: float    # the EE point's from the payload at the grasp (0 before)


def payload_inertia(payload: Payload, ee_placement: pin.SE3) -> pin.Inertia:
    """The payload's inertia in the frame of the joint that carries the EE."""
    local = pin.Inertia(payload.mass_kg, np.asarray(payload.com_ee_m, float),
                        np.diag(payload.inertia_diag_kg_m2))
    return ee_placement.act(local)


class World:
    """Held over a plant step (from its start state): the wind, the drag (its time
    constant, mass over drag slope, is seconds: 4 ms steps see it constant), the pushes
    (on the EE through the Jacobian at the step's start). At every RK4 stage: the contact,
    which is stiff."""

    def __init__(self, spec: WorldSpec, model: pin.Model, ee_frame_id: int,
                 vehicle: VehicleParams, dt_s: float, seed: int):
        self.spec = spec
        self.model = model
        self.data = model.createData()            # its own: the plant's data is ABA's
        self.ee_frame_id = ee_frame_id
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(WIND_STREAM,)))
        self.wind = None if spec.wind is None else Wind(spec.wind, dt_s, rng)
        self.drag = Drag(vehicle) if spec.wind is not None and spec.wind.drag else None
        frame = model.frames[ee_frame_id]
        self._ee_joint = frame.parentJoint
        self._bare_inertia = model.inertias[self._ee_joint].copy()
        payload = spec.payload
        self._payload_inertia = (None if payload is None
                                 else payload_inertia(payload, frame.placement))
        # where the payload sits (world z-up): the file's, or `place_payload`'s once the
        # EE reference is known
        self._payload_place_world_m = (
            None if payload is None or isinstance(payload.position_world_m, str)
            else np.asarray(payload.position_world_m, float))
        self._grasp = NO_PAYLOAD if payload is None else GRASP_PENDING
        self._grasp_distance_m = 0.0
        self._payload_held = False
        self._held_tau = np.zeros(model.nv)       # drag and pushes, over the step
        self._state: WorldState | None = None

    def _ee_motion(self, q: np.ndarray, v: np.ndarray):
        """The EE point (world), its velocity (world) and the 6 x nv Jacobian (world-aligned)."""
        J = pin.computeFrameJacobian(self.model, self.data, q, self.ee_frame_id,
                                     pin.LOCAL_WORLD_ALIGNED)
        p = pin.updateFramePlacement(self.model, self.data, self.ee_frame_id).translation
        return p, J[:3] @ v, J

    def place_payload(self, p_world_m: np.ndarray) -> None:
        """Where the payload sits (world z-up), for one placed at the EE reference."""
        self._payload_place_world_m = np.array(p_world_m, float)

    def _try_grasp(self, q: np.ndarray) -> None:
        """The grasp, once: it takes with the EE point (at q) within the payload's tolerance
        of the payload, else it is missed."""
        if self._payload_place_world_m is None:
            raise RuntimeError("the payload was never placed (World.place_payload)")
        pin.forwardKinematics(self.model, self.data, q)
        p_ee = pin.updateFramePlacement(self.model, self.data, self.ee_frame_id).translation
        self._grasp_distance_m = float(np.linalg.norm(p_ee - self._payload_place_world_m))
        took = self._grasp_distance_m <= self.spec.payload.grasp_tolerance_m
        self._grasp = GRASPED if took else GRASP_MISSED

    def _set_payload(self, t_s: float, q: np.ndarray) -> bool:
        p = self.spec.payload
        if p is None:
            return False
        if self._grasp == GRASP_PENDING and t_s >= p.grasp_s:
            self._try_grasp(q)
        held = self._grasp == GRASPED and t_s < p.release_s
        if held != self._payload_held:
            self.model.inertias[self._ee_joint] = (
                self._bare_inertia + self._payload_inertia if held else self._bare_inertia)
            self._payload_held = held
        return held

    def begin_step(self, t_s: float, q: np.ndarray, v: np.ndarray, thrust_n: np.ndarray) -> None:
        """What holds over the plant step from t_s, at its start state (q, v, thrust_n)."""
        wind = np.zeros(3) if self.wind is None else self.wind.step(t_s)
        held = self._set_payload(t_s, q)
        push_vehicle = sum((p.wrench_world for p in self.spec.pushes
                            if p.on == "vehicle" and p.active(t_s)), np.zeros(6))
        push_ee = sum((p.wrench_world for p in self.spec.pushes
                       if p.on == "ee" and p.active(t_s)), np.zeros(6))
        tau = np.zeros(self.model.nv)
        R = pin.Quaternion(q[3:7]).toRotationMatrix()       # body -> world
        drag = (np.zeros(6) if self.drag is None else
                self.drag.body_wrench(R, v[:3], v[3:6], wind, thrust_n))
        tau[:6] += drag
        tau[:3] += R.T @ push_vehicle[:3]                   # the root's wrench: body frame
        tau[3:6] += R.T @ push_vehicle[3:]
        f_contact, d, v_ee = np.zeros(3), 0.0, np.zeros(3)
        surface = self.spec.surface
        if surface is not None or push_ee.any():
            p_ee, v_ee, J = self._ee_motion(q, v)
            tau += J.T @ push_ee                            # tau_ext = J_e^T [F; T]
            if surface is not None:
                f_contact = contact_force(surface, p_ee, v_ee)
                d = max(0.0, penetration(surface, p_ee))
        self._held_tau = tau
        self._state = WorldState(t_s, wind, drag, f_contact, d, v_ee.copy(), push_vehicle,
                                 push_ee, held, self.spec.payload.mass_kg if held else 0.0,
                                 self._grasp, self._grasp_distance_m)

    def generalized_force(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The world's generalized force on the plant at an RK4 stage (q, v) (Pinocchio's
        v convention: the root's body-frame twist, then the joints' rates)."""
        if self.spec.surface is None:
            return self._held_tau
        p_ee, v_ee, J = self._ee_motion(q, v)
        f = contact_force(self.spec.surface, p_ee, v_ee)
        return self._held_tau + J[:3].T @ f if f.any() else self._held_tau   # J_e^T F

    @property
    def state(self) -> WorldState | None:
        """The last begin_step's (None before the first)."""
        return self._state
