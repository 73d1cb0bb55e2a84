"""quadarm_sim: the simulated vehicle (folder `sim/`).

The airframe description (parameters, URDF, Pinocchio models), the plant dynamics and
the sensor models. Nothing here knows about the controller or the wire.
"""
