"""The conformance cases and their rules (firmware_iface/SPEC.md; docs/conformance.md).

A case is one flight of a fresh pair; each rule is judged on one case, from the
simulator's --summary (`wire.lockstep`, `failsafe`, `stable`, the simulator's own
accounts under `wire.simulator`) and from the exit times of both processes. A rule that
needs another one (`needs`) is not judged when that one failed: its case would fail for
the same reason, so the table names the first rule broken, not its echoes.

Over 300 lines because it is the list of the protocol's rules: one case and one judge
a rule, side by side so that each verdict reads beside what it judges.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from quadarm_sitl.config import WireConfig, shipped_control_rate_hz
from quadarm_sitl.conformance.runner import DISCOVERY_TIMEOUT_S, Case, Outcome, run_case

PEER_TIMEOUT_S = WireConfig.peer_timeout_s     # SPEC.md, lost-peer rule
PEER_MARGIN_S = 1.5            # the bound: exit within peer_timeout_s + this after the kill
END_OF_RUN_BOUND_S = 2.0       # exit within this after the simulator ended the run
KILL_AT_S = 2.0                # sim time of the simulator's death in the lost-peer case
LATE_START_S = 3.0
REPLY_WINDOW = WireConfig.realtime_reply_window  # a share of the tick
RESEND_TIMEOUT_S = 0.01        # the resend and loss cases' re-send time-out
# A firmware that counts a re-sent pose sample again is one ahead of PoseCount (8 bit) and
# answers only when further re-sends of the pose tick bring its count round: 255 re-sends
# later (fewer when it counts a copy more than once). The resend case gives a silent
# command up after 200 re-sends at most, and a tick answered only after
# RESEND_STALL_BOUND re-sends (1 s of them) fails the rule: our controller's longest
# stall there is 2, lost JointState frames explain a few.
RESEND_LOST_AFTER_S = 200 * RESEND_TIMEOUT_S
RESEND_STALL_BOUND = 100
REALTIME_MAX_MISSED = 0.05     # real time: at most this share of ticks without a new answer

CASES = {
    "plain": Case("plain", "the scenario in lockstep, no faults (re-send time-out 250 ms: "
                  "no re-sends expected)", wire={"lockstep_timeout_s": 0.25}),
    "resend": Case("resend", "re-sends: 3 % of JointState frames lost and 10 % of MAVLink "
                   "datagrams duplicated (sim to controller); re-send time-out "
                   f"{RESEND_TIMEOUT_S * 1e3:g} ms, so "
                   "ticks already answered come again too; a re-sent pose tick repeats the "
                   f"pose sample with its time_boot_ms; a command silent for "
                   f"{RESEND_LOST_AFTER_S:g} s is given up",
                   wire={"lockstep_timeout_s": RESEND_TIMEOUT_S,
                         "lockstep_lost_after_s": RESEND_LOST_AFTER_S},
                   faults=["can.sim_to_controller.loss=0.03",
                           "udp.sim_to_controller.duplicate=0.1"]),
    "loss": Case("loss", "3 % UDP loss and 3 % CAN loss (sim to controller: the simulator "
                 f"injects on what it sends); re-send time-out {RESEND_TIMEOUT_S * 1e3:g} ms",
                 wire={"lockstep_timeout_s": RESEND_TIMEOUT_S},
                 faults=["udp.sim_to_controller.loss=0.03", "can.sim_to_controller.loss=0.03"]),
    "late_start": Case("late_start", f"the command started {LATE_START_S:g} s after the "
                       "simulator (which waits for its first HEARTBEAT); re-send time-out "
                       "250 ms, as in plain", late_start_s=LATE_START_S,
                       wire={"lockstep_timeout_s": 0.25}),
    "lost_peer": Case("lost_peer", f"the simulator SIGKILLs itself at sim time {KILL_AT_S:g} s "
                      "(kill.simulator_at_s)", faults=[f"kill.simulator_at_s={KILL_AT_S}"]),
    "realtime": Case("realtime", "the scenario paced by the wall clock (--mode realtime), "
                     f"reply window {REPLY_WINDOW:g} of a tick", mode="realtime"),
}


@dataclass
class Rule:
    name: str
    title: str
    case: str
    needs: tuple = ()


RULES = [
    Rule("heartbeat", "HEARTBEAT before tick 0 (discovery) and during the run", "plain"),
    Rule("answer_tick", "each answer carries the tick asked (time_usec = k dt, Tick = k)",
         "plain"),
    Rule("lockstep", "one answer per tick, every tick, the flight stable", "plain",
         ("answer_tick",)),
    Rule("end_of_run", f"EndOfRun: the command ends by itself within "
         f"{END_OF_RUN_BOUND_S:g} s of the run's end", "plain", ("lockstep",)),
    Rule("resend", "a re-sent tick is answered again; pose samples are counted by new "
         "time_boot_ms only", "resend", ("lockstep",)),
    Rule("loss", "under loss the flight is the loss-free one (lockstep is deterministic)",
         "loss", ("resend",)),
    Rule("late_start", "a command started after the simulator flies the run", "late_start",
         ("lockstep",)),
    Rule("lost_peer", f"the command exits within peer_timeout_s ({PEER_TIMEOUT_S:g} s) + "
         f"{PEER_MARGIN_S:g} s once the simulator is gone", "lost_peer", ("lockstep",)),
    Rule("realtime", "real time: answers within the reply window, no failsafe", "realtime"),
]

LOCKSTEP_RULES = [r.name for r in RULES if CASES[r.case].mode == "lockstep"]
REALTIME_RULES = [r.name for r in RULES if CASES[r.case].mode == "realtime"]


# -- what the summary says -------------------------------------------------------------
def _lock(o: Outcome) -> dict:
    return ((o.summary or {}).get("wire") or {}).get("lockstep") or {}


def _sim_accounts(o: Outcome) -> dict:
    return ((o.summary or {}).get("wire") or {}).get("simulator") or {}


def _flew(o: Outcome) -> str:
    """One line: ticks, stalls, re-sends, misses, failsafe."""
    s, lk = o.summary, _lock(o)
    if s is None:
        return f"the simulator left no summary (exit status {o.sim_rc}; {o.tail('sim', 1)})"
    fs = s.get("failsafe")
    text = (f"{lk.get('ticks', 0)} ticks, {lk.get('stalls', 0)} stalls, "
            f"{lk.get('resends', 0)} re-sends, {lk.get('missed', 0)} missed")
    if fs:
        text += f"; failsafe at {fs.get('engaged_at_s', 0):.3f} s ({fs.get('reason')})"
    elif not s.get("stable"):
        text += f"; diverged ({s.get('divergence_reason')})"
    return text


def _flown_clean(o: Outcome) -> tuple[bool, str]:
    s, lk = o.summary, _lock(o)
    if s is None:
        return False, _flew(o)
    ok = (not s.get("failsafe") and s.get("stable") and lk.get("missed", 0) == 0
          and not s.get("interrupted"))
    return bool(ok), _flew(o)


def _exit_text(o: Outcome) -> str:
    if o.cmd_stopped:
        return "still running: ended by the check"
    return f"exit status {o.cmd_rc}"


# -- the judges: (passed, what the controller did) ---------------------------------------
def judge_heartbeat(o: Outcome) -> tuple[bool, str]:
    s = o.summary
    if s is None or o.sim_exit is None:
        return False, _flew(o)
    before = (o.sim_exit - o.sim_start) - (s.get("wall_time_s") or 0.0)
    heard_first = before < o.discovery_timeout_s
    during = _sim_accounts(o).get("mavlink", {}).get("heartbeat", 0)
    did = (f"tick 0 started {before:.1f} s after the simulator did (it waits up to "
           f"{o.discovery_timeout_s:g} s for a HEARTBEAT); {during} HEARTBEATs during "
           f"{s.get('sim_time_s', 0):.1f} s of sim time")
    if not heard_first:
        return False, did + ": no HEARTBEAT before tick 0"
    if during < 1:
        return False, did + ": no HEARTBEAT during the run"
    return True, did


def judge_answer_tick(o: Outcome) -> tuple[bool, str]:
    s, lk = o.summary, _lock(o)
    if s is None:
        return False, _flew(o)
    missed, ticks, stalls = lk.get("missed", 0), lk.get("ticks", 0), lk.get("stalls", 0)
    if missed == 0 and not s.get("failsafe"):
        return True, f"{ticks} ticks, each answered with its own time_usec and Tick"
    acc = _sim_accounts(o)
    can = acc.get("can", {})
    frames = can.get("received", 0) + can.get("out_of_window", 0)
    telemetry = (s.get("config", {}).get("wire", {}) or {}).get("telemetry", True)
    msgs = acc.get("mavlink", {}).get("received", 0)
    per_tick = 2 if telemetry else 1
    answered = ticks - missed + stalls        # complete answers and answers to re-sends
    extra_frames = frames - 3 * answered
    extra_msgs = msgs - per_tick * answered
    if extra_frames > 15 or extra_msgs > 5 * per_tick:
        return False, (f"answers kept coming while the simulator re-sent and finally gave "
                       f"the controller up ({_flew(o)}): {frames} JointTorque frames "
                       f"({can.get('out_of_window', 0)} for ticks not flown) and {msgs} "
                       f"MAVLink answers for {ticks - missed} ticks answered: they carry "
                       f"another tick's time_usec / Tick")
    return True, f"no answer for another tick seen ({_flew(o)}: see lockstep)"


def judge_lockstep(o: Outcome) -> tuple[bool, str]:
    ok, did = _flown_clean(o)
    lk = _lock(o)
    if ok:
        lat = lk.get("reply_latency_ms", {})
        if lat:
            did += f"; reply latency p50 {lat.get('p50', 0):.2f} ms p99 {lat.get('p99', 0):.2f} ms"
    return ok, did


def judge_end_of_run(o: Outcome) -> tuple[bool, str]:
    after = o.cmd_after_sim_s
    if o.sim_exit is None:
        return False, "the simulator did not end"
    if o.summary is None:
        return False, _flew(o)
    if after is None:
        return False, (f"still running {END_OF_RUN_BOUND_S + 3:g} s after the run's end "
                       f"(EndOfRun sent 3 times): ended by the check")
    did = (f"ended {after:+.2f} s after the simulator ({_exit_text(o)})" if after >= 0 else
           f"ended {-after:.2f} s before the simulator finished its summary ({_exit_text(o)})")
    return after <= END_OF_RUN_BOUND_S and not o.cmd_stopped, did


def _stalled_tick(o: Outcome, stall: dict) -> str:
    """The stall in words: "tick K (a pose tick) was re-sent N times"."""
    cond = (o.summary.get("config") or {}).get("conditions") or {}
    ticks_per_pose = round(_control_rate_hz(o.summary) / float(cond.get("pose_rate_hz", 25.0)))
    kind = "a pose tick" if stall["tick"] % ticks_per_pose == 0 else "no pose tick"
    return f"tick {stall['tick']} ({kind}) was re-sent {stall['resends']} times"


def judge_resend(o: Outcome) -> tuple[bool, str]:
    ok, did = _flown_clean(o)
    lk = _lock(o)
    stall = lk.get("longest_stall")
    if not ok and lk.get("missed", 0) > 0 and stall:
        return False, (f"{did}: {_stalled_tick(o, stall)} without an answer before the "
                       "simulator gave the command up: it waits for a PoseCount that does "
                       "not come, as a command does that counted a re-sent or duplicated "
                       "pose sample (the same time_boot_ms) as a new one: its count is ahead")
    if ok and stall and stall["resends"] >= RESEND_STALL_BOUND:
        return False, (f"{did}: {_stalled_tick(o, stall)} before it was answered, as "
                       "when a command counts a re-sent or duplicated pose sample (the same "
                       "time_boot_ms) as a new one: its count, ahead of PoseCount, comes "
                       "round to it again only after up to 255 re-sends (PoseCount is 8 bit)")
    if ok and lk.get("resends", 0) == 0:
        return False, did + ": no re-send happened (the case was not exercised)"
    return ok, did


def judge_loss(o: Outcome, plain: Outcome | None) -> tuple[bool, str]:
    ok, did = _flown_clean(o)
    if not ok:
        return ok, did
    if plain is None or plain.summary is None:
        return ok, did
    keys = ("ee_pos_err_max_m", "ee_rot_err_max_rad", "rotor_thrust_min_n", "rotor_thrust_max_n")
    diff = {k: (o.summary.get(k), plain.summary.get(k)) for k in keys
            if o.summary.get(k) != plain.summary.get(k)}
    if diff:
        k, (a, b) = next(iter(diff.items()))
        return False, f"{did}; the flight differs from the loss-free one ({k} {a} vs {b})"
    return True, did + "; the flight equals the loss-free one (metrics identical)"


def judge_late_start(o: Outcome) -> tuple[bool, str]:
    return _flown_clean(o)


def judge_lost_peer(o: Outcome) -> tuple[bool, str]:
    if o.sim_rc != -9:
        return False, (f"the simulator was not killed (exit status {o.sim_rc}: the run ended "
                       f"before {KILL_AT_S:g} s of sim time): the case was not exercised")
    after = o.cmd_after_sim_s
    if after is None:
        return False, (f"still running {5:g} s after the simulator died: ended by the check")
    did = f"exited {after:.2f} s after the simulator died ({_exit_text(o)})"
    if after > PEER_TIMEOUT_S + PEER_MARGIN_S:
        return False, did + f": later than {PEER_TIMEOUT_S + PEER_MARGIN_S:g} s"
    if after < PEER_TIMEOUT_S - 0.5:
        return False, did + f": before peer_timeout_s ({PEER_TIMEOUT_S:g} s) had passed"
    return True, did


def judge_realtime(o: Outcome) -> tuple[bool, str]:
    s, lk = o.summary, _lock(o)
    if s is None:
        return False, _flew(o)
    rt = (s.get("wire") or {}).get("realtime") or {}
    ticks, missed = lk.get("ticks", 0), lk.get("missed", 0)
    lat = lk.get("reply_latency_ms", {})
    did = (f"{ticks} ticks, {missed} without a new answer in the window "
           f"({100 * missed / max(ticks, 1):.2f} %); reply latency p50 {lat.get('p50', 0):.2f} "
           f"ms p99 {lat.get('p99', 0):.2f} ms; simulator deadline misses "
           f"{rt.get('deadline_miss_pct', 0):.2f} %")
    if s.get("failsafe"):
        return False, did + f"; failsafe at {s['failsafe'].get('engaged_at_s', 0):.3f} s"
    if not s.get("stable"):
        return False, did + f"; diverged ({s.get('divergence_reason')})"
    window_ms = REPLY_WINDOW * 1e3 / _control_rate_hz(s)
    if missed > REALTIME_MAX_MISSED * ticks:
        return False, did + f": over {100 * REALTIME_MAX_MISSED:g} % of the ticks missed"
    if lat.get("p50", 0.0) > window_ms:
        return False, did + f": the median answer comes after the window ({window_ms:.2f} ms)"
    return True, did


def _control_rate_hz(s: dict) -> float:
    cond = (s.get("config") or {}).get("conditions") or {}
    return float(cond.get("control_rate_hz", shipped_control_rate_hz()))


JUDGES = {"heartbeat": judge_heartbeat, "answer_tick": judge_answer_tick,
          "lockstep": judge_lockstep, "end_of_run": judge_end_of_run,
          "resend": judge_resend, "late_start": judge_late_start,
          "lost_peer": judge_lost_peer, "realtime": judge_realtime}


def run_conformance(command: list[str], workdir: Path, scenario: str = "builtin:short_hop",
                    telemetry: bool = True, mode: str = "lockstep", rules=None,
                    on_case=None, discovery_timeout_s: float = DISCOVERY_TIMEOUT_S
                    ) -> list[dict]:
    """Fly the cases the rules need (each once), judge every rule; rows of the table."""
    wanted = {"lockstep": LOCKSTEP_RULES, "realtime": REALTIME_RULES,
              "all": LOCKSTEP_RULES + REALTIME_RULES}[mode]
    if rules:
        wanted = [r for r in wanted if r in rules]
    outcomes: dict[str, Outcome] = {}
    verdicts: dict[str, str] = {}
    rows = []
    for rule in RULES:
        if rule.name not in wanted:
            continue
        case = CASES[rule.case]
        failed = [n for n in rule.needs if verdicts.get(n) in ("FAIL", "SKIP")]
        row = {"rule": rule.name, "title": rule.title, "case": case.name, "sent": case.what}
        if failed:
            verdicts[rule.name] = "SKIP"
            rows.append(row | {"result": "SKIP", "did": f"not judged: needs {', '.join(failed)}, "
                                                       "which failed"})
            continue
        if case.name not in outcomes:
            if on_case:
                on_case(case)
            outcomes[case.name] = run_case(case, command, workdir, scenario, telemetry,
                                           discovery_timeout_s)
        o = outcomes[case.name]
        if rule.name == "loss":
            ok, did = judge_loss(o, outcomes.get("plain"))
        else:
            ok, did = JUDGES[rule.name](o)
        verdicts[rule.name] = "PASS" if ok else "FAIL"
        rows.append(row | {"result": verdicts[rule.name], "did": did,
                           "command_exit_status": o.cmd_rc, "simulator_exit_status": o.sim_rc,
                           "command_log": str(o.cmd_log)})
    return rows
