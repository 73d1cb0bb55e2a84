"""The flight log's topic names, defined once (docs/log-format.md has the table).

The recorder writes them, the reader decodes them, the exports, the analysis and the
tests read them: all by these names.
"""

from __future__ import annotations

# -- the plant's side and the controller's internals: every tick --------------------------
TRUTH = "/truth/state"                       # quadarm.PlantTruth
DESIRED_EE = "/desired/ee"                   # quadarm.DesiredEE
COMMANDS = "/commands/applied"               # quadarm.Commands
INTERNALS = "/controller/internals"          # quadarm.ControllerInternals
WORLD = "/world/state"                       # quadarm.WorldState (scenarios with a world)
EE_ERROR = "/ee/error"                       # quadarm.EeError: the metrics' EE errors
FLIGHT_STATUS = "/flight/status"             # quadarm.FlightStatus: once a second

# -- the wire (wire runs only) ---------------------------------------------------------------
MAVLINK_SIM_TO_CONTROLLER = "/mavlink/sim_to_controller"    # quadarm.MavlinkMessage
MAVLINK_CONTROLLER_TO_SIM = "/mavlink/controller_to_sim"    # quadarm.MavlinkMessage
CAN_JOINT_BUS = "/can/joint_bus"             # quadarm.CanFrame
WIRE_EVENTS = "/wire/events"                 # quadarm.WireEvent: resend, failsafe, fault

# -- Foxglove's well-known schemas (Protobuf): every 5th tick ----------------------------------
TF = "/tf"                                   # foxglove.FrameTransforms
EE_DESIRED_POSE = "/ee/desired"              # foxglove.PoseInFrame
EE_ACTUAL_POSE = "/ee/actual"                # foxglove.PoseInFrame
WORLD_SCENE = "/world/scene"                 # foxglove.SceneUpdate: wind, forces, surface

MAVLINK = (MAVLINK_SIM_TO_CONTROLLER, MAVLINK_CONTROLLER_TO_SIM)
WORLD_TOPICS = (WORLD, WORLD_SCENE)           # only a scenario with a world has them
WIRE_TRAFFIC = (*MAVLINK, CAN_JOINT_BUS)     # the messages only a wire run carries
WIRE = (*WIRE_TRAFFIC, WIRE_EVENTS)          # everything of the wire in the log
FLIGHT = (TRUTH, DESIRED_EE, COMMANDS, INTERNALS, EE_ERROR)   # lockstep: the same each run
STATUS = (FLIGHT_STATUS,)                    # wall-clock figures: not the same each run
JSON = (*FLIGHT, WORLD, *WIRE, *STATUS)      # message encoding json (a JSON Schema each)
PROTOBUF = (TF, EE_DESIRED_POSE, EE_ACTUAL_POSE, WORLD_SCENE)
ALL = (*JSON, *PROTOBUF)
