"""A fuzzer at a running pair: every category of bad input at once,
in lockstep and in real time, from an attacker node inside the pair's namespace
(tests/fuzz_jobs.py): random bytes from a foreign address and, through a raw socket, from
the peer's own address (junk, truncated and bit-flipped MAVLink 2, MAVLink 1, NaN / inf /
huge commands from a foreign system id); on the joint bus, datagrams that are no frame,
ids not ours, extended ids, our ids with a wrong DLC, as CAN FD, as remote frames, frames
for far past and far future ticks, and forged EndOfRun sets of a tick already answered.

Asserted: no crash and no hang; the lockstep flight is bit-identical to the untouched one
with the same seed; each injected item is counted under its own counter; the log is
complete and read by mcap's indexed reader."""

import pytest

from identity import assert_same_log, assert_same_summary, log_messages
from netns import have_netns, run_job
from quadarm_sitl.flightlog import topics
from quadarm_sitl.wire.reports import merge
from realtime_pace import PaceProbe, skip_if_the_machine_lags

pytestmark = pytest.mark.skipif(not have_netns(), reason="no private network namespace here")

FLIGHT_TOPICS = (*topics.FLIGHT, *topics.PROTOBUF)
# what the fuzzer adds to a lockstep flight's summary: the simulator's counts of its bad
# datagrams and frames (each counted under its own counter: below)
FUZZED = ("wire.simulator.can", "wire.simulator.mavlink", "wire.simulator.foreign_datagrams")
MODES = ["lockstep", pytest.param("realtime", marks=pytest.mark.realtime)]


@pytest.fixture(scope="module")
def fuzzed(request):
    """(mode, the job's result, the pace probe beside the flights, the fuzzed flight's
    summary merged with the controller's report: what the real-time gate reads)."""
    with PaceProbe() as probe:
        r = run_job("fuzz", request.param, jobs="fuzz_jobs.py", timeout=600)
    flown = r["fuzzed"]
    merged = merge(flown["summary"], flown["report"]) if flown["summary"] else None
    return request.param, r, probe, merged


@pytest.mark.parametrize("fuzzed", MODES, indirect=True)
def test_no_crash_no_hang_and_the_log_is_complete(fuzzed):
    _mode, r, probe, merged = fuzzed
    assert r["started"] and r["rounds"] > 20, r["sent"]
    with skip_if_the_machine_lags(merged, probe):
        for side in ("sim", "controller"):
            end = r["fuzzed"][side]
            assert not end["hung"] and end["rc"] == 0, (side, end["stderr"])
        summary = r["fuzzed"]["summary"]
        assert summary["interrupted"] is None and summary["sim_time_s"] == 4.0
        assert summary["stable"] and summary["failsafe"] is None
    assert log_messages(r["fuzzed"]["log"], topics=FLIGHT_TOPICS)


@pytest.mark.parametrize("fuzzed", ["lockstep"], indirect=True)   # real time: not repeatable
def test_the_lockstep_flight_is_bit_identical_to_the_untouched_one(fuzzed):
    _mode, r, _probe, _merged = fuzzed
    assert_same_summary(r["fuzzed"]["summary"], r["reference"]["summary"], apart=FUZZED)
    assert_same_log(r["fuzzed"]["log"], r["reference"]["log"], topics=FLIGHT_TOPICS)
    # the wire's own traffic was untouched too: the same messages and frames both ways
    # (the controller's CAN `received` also holds the forged EndOfRun sets: counted below).
    # A re-send (a loaded machine) transmits copies: then only the messages packed compare
    for run in ("reference", "fuzzed"):
        r[run]["sides"] = (r[run]["summary"]["wire"]["simulator"], r[run]["report"])
    resent = any(r[run]["summary"]["wire"]["lockstep"]["resends"] for run in ("reference", "fuzzed"))
    for (ref_side, fuzz_side) in zip(r["reference"]["sides"], r["fuzzed"]["sides"]):
        for key in ("sent", "heartbeat_sent") + (() if resent else ("received", "heartbeat")):
            assert ref_side["mavlink"][key] == fuzz_side["mavlink"][key], key
        if not resent:
            assert ref_side["can"]["sent"] == fuzz_side["can"]["sent"]
    if not resent:
        assert r["reference"]["sides"][0]["can"]["received"] == \
            r["fuzzed"]["sides"][0]["can"]["received"]


@pytest.mark.parametrize("fuzzed", MODES, indirect=True)
def test_each_injected_item_is_counted_under_its_own_counter(fuzzed):
    mode, r, _probe, _merged = fuzzed          # counts do not depend on the pace: no gate
    n = r["sent"]
    # datagrams the kernel dropped for a full receive buffer (a very busy machine) never
    # reached a counter: each count may then fall short by that many, never exceed
    lost = r["udp_receive_buffer_errors"]

    def counted(value, sent, what):
        assert sent - lost <= value <= sent, (what, value, sent, lost)

    sim = r["fuzzed"]["summary"]["wire"]["simulator"]
    ctl = r["fuzzed"]["report"]
    for side, node in (("sim", sim), ("ctl", ctl)):
        m = node["mavlink"]
        counted(node["foreign_datagrams"], n[f"udp_foreign_address_to_{side}"], side)
        counted(m["mavlink1"], n[f"udp_mavlink1_to_{side}"], side)
        counted(m["unexpected_sender"], n[f"udp_foreign_sysid_to_{side}"], side)
        assert m["unknown"] == 0 and m["bad_signature"] == 0, side
        # junk and truncated frames are one malformed each; a flipped bit one or two
        # (a flip in the length field splits the frame)
        one_each = n[f"udp_junk_to_{side}"] + n[f"udp_truncated_to_{side}"]
        flips = n[f"udp_bitflip_to_{side}"]
        assert one_each + flips - lost <= m["malformed"] <= one_each + 2 * flips, side
        c = node["can"]
        counted(c["unreadable"], n["can_unreadable"], side)
        counted(c["foreign"], n["can_foreign_id"] + n["can_extended_id"], side)
    for kind, node in (("torque", sim), ("state", ctl)):
        c = node["can"]
        counted(c["malformed"], n[f"can_wrong_dlc_{kind}"] + n[f"can_fd_{kind}"]
                + n[f"can_remote_{kind}"], kind)
        counted(c["out_of_window"], n[f"can_past_tick_{kind}"] + n[f"can_future_tick_{kind}"],
                kind)
    # a forged EndOfRun set is three well-formed frames of a recent tick: received, and
    # ignored as an end (the controller flew on)
    counted(ctl["forged_end_of_run"], n["forged_end_of_run_sets"], "forged EndOfRun")
    counted(ctl["can"]["received"] - sim["can"]["sent"], 3 * n["forged_end_of_run_sets"],
            "forged frames received")
    if mode == "lockstep":
        assert sim["can"]["received"] == ctl["can"]["sent"]
