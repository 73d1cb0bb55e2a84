"""The `resend` rule's judge on the simulator's summaries of the flights it sees
(quadarm_sitl.conformance.cases; docs/conformance.md): a tick answered only after as many
re-sends as a pose count ahead of PoseCount takes to come round fails it, naming the tick;
the few re-sends lost frames bring pass. The flights themselves: test_conformance.py and
test_conformance_broken.py."""

from __future__ import annotations

from pathlib import Path

from quadarm_sitl.config import load_run_config
from quadarm_sitl.conformance.cases import CASES, RESEND_STALL_BOUND, judge_resend
from quadarm_sitl.conformance.runner import Outcome


def resend_case_flown(longest_stall: dict, missed: int = 0) -> Outcome:
    """The resend case's outcome, as the simulator's summary has it: 1000 ticks, stable,
    `longest_stall` the tick re-sent most; `missed` ticks flown under the failsafe once
    the command was given up."""
    summary = {"stable": missed == 0, "failsafe": None, "interrupted": None,
               "config": load_run_config().to_dict(),
               "wire": {"lockstep": {"ticks": 1000, "stalls": 90,
                                     "resends": 90 + longest_stall["resends"],
                                     "longest_stall": longest_stall, "missed": missed}}}
    if missed:
        summary["failsafe"] = {"engaged_at_s": 0.004, "reason": "the controller is lost"}
    return Outcome(CASES["resend"], summary, 0, 0, 0.0, 5.0, 0.0, 5.1, False,
                   Path("simulator.log"), Path("command.log"))


def test_a_tick_answered_after_its_pose_count_came_round_fails_the_rule():
    ok, did = judge_resend(resend_case_flown({"tick": 40, "resends": 127}))
    assert not ok
    assert "tick 40 (a pose tick) was re-sent 127 times before it was answered" in did
    assert "a re-sent or duplicated pose sample (the same time_boot_ms)" in did


def test_re_sends_that_lost_frames_explain_pass_the_rule():
    assert judge_resend(resend_case_flown({"tick": 13, "resends": 2})) == (
        True, "1000 ticks, 90 stalls, 92 re-sends, 0 missed")
    ok, _ = judge_resend(resend_case_flown({"tick": 40, "resends": RESEND_STALL_BOUND - 1}))
    assert ok


def test_a_command_given_up_fails_the_rule_naming_the_tick_it_waited_on():
    ok, did = judge_resend(resend_case_flown({"tick": 1, "resends": 199}, missed=125))
    assert not ok
    assert "tick 1 (no pose tick) was re-sent 199 times without an answer" in did
