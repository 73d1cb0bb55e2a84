"""The paper's hierarchical controller (Section III): the flight firmware's stand-in.

It sees only `Measurements` and returns `Commands`; it builds its own nominal model of
the vehicle from the airframe description, never the plant's state.
"""

from .paper import ControllerInternals, PaperController

__all__ = ["PaperController", "ControllerInternals"]
