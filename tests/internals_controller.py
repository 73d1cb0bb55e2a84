"""A user controller with internals of its own (the example controller, examples/
hover_pd.py, and a few named values): flown by tests/test_user_internals.py."""

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location(
    "hover_pd_example", Path(__file__).resolve().parents[1] / "examples" / "hover_pd.py")
_example = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_example)


class WithInternals(_example.HoverPD):
    def step(self, t_s, meas):
        self.t, self.cmd = t_s, super().step(t_s, meas)
        return self.cmd

    def internals(self):
        return {"thrust_sum": float(self.cmd.rotor_thrust_n.sum()),
                "tau": self.cmd.joint_torque_nm, "t_twice": 2.0 * self.t,
                "not a name": 1.0, "text": "left out"}
