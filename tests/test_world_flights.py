"""The world's built-ins flown (docs/scenarios.md, "The world"): over the wire in lockstep
they fly the in-process flight; a payload's grasp is in the truth and in the EE error, from
the grasp on only, and a grasp out of the EE's reach is missed, said so, and flown on
without the payload; a contact force is logged as the surface's stiffness times the
penetration (plus its damping); `analyze` draws the world beside the errors."""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import make_reader
from mcap.writer import Writer

from quadarm_sitl.analysis.plots import write_plots
from quadarm_sitl.analysis.recompute import recompute_summary
from quadarm_sitl.config import config_record, load_run_config, shipped_control_rate_hz
from quadarm_sitl.config.files import BUILTIN
from quadarm_sitl.flight.inproc import run_inproc
from quadarm_sitl.flight.summary import format_summary
from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.flightlog.reader import read_log
from quadarm_sitl.flightlog.recorder import FlightRecorder, channel_spec

WORLD_BUILTINS = ("hover_in_gusts", "helix_in_wind", "pick_and_place", "push_wall")


# For the suite's time the two wind built-ins are flown for 8 s: hover_in_gusts' first 8 s
# (the ramp in and the gusts), helix_in_wind's wind with its helix a fifth as long (half a
# turn in 8 s, the same speed); the payload's and the contact's built-ins whole.
SHORTENED = {"hover_in_gusts": (("duration_s = 20.0", "duration_s = 8.0"),),
             "helix_in_wind": (("duration_s = 36.0", "duration_s = 8.0"),
                               ("move_duration_s = 31.0", "move_duration_s = 6.2"),
                               ("turns = 2.5", "turns = 0.5"))}


@pytest.mark.parametrize("name", WORLD_BUILTINS)
def test_each_world_builtin_flies_the_in_process_flight_in_lockstep(tmp_path, name):
    from test_wire import assert_lockstep_flies_the_in_process_flight
    path = BUILTIN[name]
    if name in SHORTENED:
        text = path.read_text()
        for old, new in SHORTENED[name]:
            assert old in text
            text = text.replace(old, new, 1)
        path = tmp_path / f"{name}.toml"
        path.write_text(text)
    assert_lockstep_flies_the_in_process_flight(tmp_path, "--scenario", str(path),
                                                "--seed", "2")


def _logged(tmp_path, scenario: str, label: str, seed: int = 1):
    cfg = load_run_config(overrides={"scenario": scenario, "seed": seed})
    path = tmp_path / f"{label}.mcap"
    with FlightRecorder(path, config_record(cfg), cfg.seed, "inproc") as rec:
        summary = run_inproc(cfg, recorder=rec, trace_path=tmp_path / f"{label}.npz")
        rec.finish(summary)
    return summary, read_log(path), np.load(tmp_path / f"{label}.npz")["ee"]


def test_a_grasp_shows_in_the_truth_and_in_the_error_from_the_grasp_on(tmp_path):
    """pick_and_place against the same file without its [payload]: the same flight, bit for
    bit, up to the grasp (4 s); the payload's 0.2 kg in the logged world from the grasp to
    the release; the EE's path moved by it after the grasp; analyze draws world.png."""
    text = BUILTIN["pick_and_place"].read_text()
    bare = tmp_path / "no_payload.toml"
    bare.write_text(text[:text.index("[payload]")])
    s_with, log, ee_with = _logged(tmp_path, str(BUILTIN["pick_and_place"]), "with")
    _s, _log, ee_without = _logged(tmp_path, str(bare), "without")
    before = ee_with[:, 0] < 4.0
    assert np.array_equal(ee_with[before], ee_without[before])
    after = (ee_with[:, 0] >= 4.0) & (ee_with[:, 0] < 8.0)
    moved = np.linalg.norm(ee_with[after, 1:4] - ee_without[after, 1:4], axis=1)
    assert moved.max() > 2e-3
    world = [(d["t_s"], d["payload_mass_kg"]) for _t, d in log.topic(T.WORLD)]
    assert all(m == (0.2 if 4.0 <= t < 11.0 else 0.0) for t, m in world)   # the plant's clock
    assert s_with["world"]["payload_held_s"] == pytest.approx(7.0, abs=0.005)
    assert s_with["world"]["payload_grasp"] == "grasped"
    assert 0.0 < s_with["world"]["payload_grasp_distance_m"] <= 0.03
    assert recompute_summary(log)["world"] == s_with["world"]
    written = {p.name for p in write_plots(log, tmp_path / "plots")}
    assert "world.png" in written
    assert "world.png" not in {p.name for p in write_plots(_log, tmp_path / "bare_plots")}


def test_the_logged_contact_force_is_stiffness_times_penetration(tmp_path):
    """push_wall: every logged tick in contact has F_n = k d - c v_n along the normal (the
    friction across it), and the summary's contact time is the ticks in contact."""
    summary, log, _ee = _logged(tmp_path, str(BUILTIN["push_wall"]), "wall")
    surface = load_run_config(overrides={"scenario": str(BUILTIN["push_wall"])}).scenario.world.surface
    n = np.asarray(surface.normal_world)
    rows = [d for _t, d in log.topic(T.WORLD) if d["penetration_m"] > 0.0]
    assert len(rows) > 50
    for d in rows:
        f = np.asarray(d["contact_force_world_n"])
        v_n = float(np.asarray(d["ee_v_world_m_s"]) @ n)
        expected = max(0.0, surface.stiffness_n_m * d["penetration_m"] - surface.damping_n_s_m * v_n)
        assert float(f @ n) == pytest.approx(expected, rel=1e-9, abs=1e-12)
    assert summary["world"]["contact_time_s"] == pytest.approx(
        len(rows) / shipped_control_rate_hz())
    assert summary["world"]["contact_force_max_n"] > 0.0
    # the 3-D view: the wall as a plate, and an arrow for the contact force while in contact
    touching = {round(d["t_s"], 3) for d in rows
                if np.linalg.norm(d["contact_force_world_n"]) > 1e-3}
    scenes = [(t, SceneUpdate.FromString(data)) for t, data in log.topic(T.WORLD_SCENE)]
    assert scenes and all(len(sc.entities[0].cubes) == 1 for _t, sc in scenes)
    arrows = [len(sc.entities[0].arrows) for t, sc in scenes if round(t * 1e-9, 3) in touching]
    assert arrows and all(n == 1 for n in arrows)


def _pick_and_place(tmp_path, label: str, *changes: tuple[str, str]) -> str:
    """The built-in pick_and_place with `changes` (old, new) made to its text."""
    text = BUILTIN["pick_and_place"].read_text()
    for old, new in changes:
        assert old in text
        text = text.replace(old, new, 1)
    path = tmp_path / f"{label}.toml"
    path.write_text(text)
    return str(path)


def test_a_grasp_ordered_far_from_the_payload_is_missed_and_the_flight_goes_on(tmp_path):
    """pick_and_place's grasp ordered at 2 s, a second before the EE is down at the payload
    (the controller not told): the grasp is missed, in the log from 2 s on and in the
    summary (with the EE's distance from the payload then, in analyze's recomputation too,
    and in the printed lines); the flight goes on to its end without the payload: the
    plant never carries its mass, and the EE flies the path of the file without a
    [payload], bit for bit."""
    early = _pick_and_place(tmp_path, "early", ("grasp_s = 4.0", "grasp_s = 2.0"),
                            ("told = true", "told = false"))
    text = BUILTIN["pick_and_place"].read_text()
    bare = tmp_path / "no_payload.toml"
    bare.write_text(text[:text.index("[payload]")])
    summary, log, ee = _logged(tmp_path, early, "early")
    _s, _log, ee_bare = _logged(tmp_path, str(bare), "bare")
    assert summary["stable"] and summary["sim_time_s"] == pytest.approx(18.0)
    assert np.array_equal(ee, ee_bare)
    at_2s = ee[np.searchsorted(ee[:, 0], 2.0 - 1e-9), 1:4]
    distance = float(np.linalg.norm(at_2s - np.array([0.0, 0.0, -0.62])))
    assert distance > 0.1
    world = summary["world"]
    assert world["payload_grasp"] == "missed" and world["payload_held_s"] == 0.0
    assert world["payload_grasp_distance_m"] == pytest.approx(distance, abs=1e-9)
    records = [d for _t, d in log.topic(T.WORLD)]
    schema = jsonschema.Draft202012Validator(json.loads(channel_spec(T.WORLD).schema_data))
    for d in records[:: len(records) // 20] + records[-1:]:
        schema.validate(d)
    assert all(d["payload_mass_kg"] == 0.0 and not d["payload_held"] for d in records)
    assert all(d["payload_grasp"] == ("missed" if d["t_s"] >= 2.0 - 1e-9 else "pending")
               for d in records)
    assert recompute_summary(log)["world"] == world
    assert (f"payload grasp        MISSED at 2.00 s: the EE {distance * 1e3:.1f} mm from it "
            "(tolerance 30.0 mm); flew on without it") in format_summary(summary)


def test_a_payload_at_the_ee_reference_is_grasped_in_lockstep_as_in_process(tmp_path):
    """pick_and_place with its payload placed where the EE reference is at the grasp time
    (no coordinates): grasped, over the wire in lockstep as in process (the simulator
    process places it from its own reference)."""
    from test_wire import assert_lockstep_flies_the_in_process_flight
    path = _pick_and_place(tmp_path, "at_reference",
                           ("position_world_m = [0.0, 0.0, -0.62]",
                            'position_world_m = "ee_reference_at_grasp"'))
    assert_lockstep_flies_the_in_process_flight(tmp_path, "--scenario", path, "--seed", "2")
    for transport in ("wire", "inproc"):
        world = json.loads((tmp_path / f"{transport}.json").read_text())["world"]
        assert world["payload_grasp"] == "grasped", transport
        assert world["payload_held_s"] == pytest.approx(7.0, abs=0.005)


def _without_grasp_fields(src, dst) -> None:
    """A copy of the log `src` whose /world/state records lack the grasp's two fields, as
    the logs written before them."""
    with open(src, "rb") as f_in, open(dst, "wb") as f_out:
        reader = make_reader(f_in)
        writer = Writer(f_out)
        writer.start()
        schemas, channels = {}, {}
        for schema, channel, message in reader.iter_messages():
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding,
                                                            schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id],
                    channel.metadata)
            data = message.data
            if channel.topic == T.WORLD:
                record = json.loads(data)
                del record["payload_grasp"], record["payload_grasp_distance_m"]
                data = json.dumps(record).encode()
            writer.add_message(channels[channel.id], message.log_time, data,
                               message.publish_time, message.sequence)
        for metadata in reader.iter_metadata():
            if metadata.name == "summary":
                summary = json.loads(metadata.metadata["json"])
                for key in ("payload_grasp", "payload_grasp_distance_m"):
                    del summary["world"][key]
                metadata.metadata["json"] = json.dumps(summary)
            writer.add_metadata(metadata.name, metadata.metadata)
        writer.finish()


def test_analyze_recomputes_the_world_of_a_log_without_the_grasp_fields(tmp_path):
    """A world log whose records have no grasp fields (a version without them wrote it):
    `analyze` recomputes its run's `world`, without them."""
    scenario = tmp_path / "hover.toml"
    scenario.write_text(BUILTIN["hover"].read_text().replace("duration_s = 20.0", "duration_s = 5.0")
                        + '[payload]\nmass_kg = 0.01\nposition_world_m = "ee_reference_at_grasp"\n'
                          "grasp_s = 4.0\n")
    summary, _log, _ee = _logged(tmp_path, str(scenario), "new")
    old = tmp_path / "old.mcap"
    _without_grasp_fields(tmp_path / "new.mcap", old)
    world = recompute_summary(read_log(old))["world"]
    assert world == {k: v for k, v in summary["world"].items()
                     if k not in ("payload_grasp", "payload_grasp_distance_m")}
    assert world["payload_held_s"] == pytest.approx(1.0, abs=0.005)
