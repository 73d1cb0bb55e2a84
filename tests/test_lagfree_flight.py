"""The `lagfree` profile flown (docs/gains.md): it takes the lag out of the EE tracking
(the paper task in paper conditions, against `default` on the same seed), and over the
wire in lockstep it flies the in-process flight within the wire's quantisation."""

from __future__ import annotations

from quadarm_sitl.config import load_run_config
from quadarm_sitl.flight.inproc import run_inproc


def test_lagfree_takes_the_lag_out_of_the_paper_task():
    """Seed 1: the peak EE errors fall to less than half of `default`'s (position and
    orientation) with the rotors no wider than `default`'s, and the final errors are no
    worse."""
    flights = {g: run_inproc(load_run_config(overrides={"gains": g, "seed": 1}))
               for g in ("default", "lagfree")}
    d, lf = flights["default"], flights["lagfree"]
    assert lf["stable"]
    for key in ("ee_pos_err_max_m", "ee_rot_err_max_rad"):
        assert lf[key] < 0.5 * d[key], key
    for key in ("ee_pos_err_final_m", "ee_rot_err_final_rad"):
        assert lf[key] <= d[key], key
    assert lf["rotor_thrust_min_n"] >= d["rotor_thrust_min_n"] - 2.0
    assert lf["rotor_thrust_max_n"] <= d["rotor_thrust_max_n"] + 1.0


def test_lagfree_in_lockstep_equals_in_process(tmp_path):
    from test_wire import assert_lockstep_flies_the_in_process_flight
    assert_lockstep_flies_the_in_process_flight(tmp_path, "--gains", "lagfree", "--seed", "3")
