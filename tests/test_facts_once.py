"""Facts the code states once: the other places that need one import it, or a test holds
them equal to it (the shipped run file's [wire] defaults, the run options of the command
line and of the child processes)."""

from __future__ import annotations

import importlib

from quadarm_sitl.flight import metrics


def test_the_tune_reports_final_window_is_the_metrics_one(monkeypatch):
    import quadarm_sitl.sweeps.tune_report as tune_report
    monkeypatch.setattr(metrics, "FINAL_WINDOW_S", 7.0)
    try:
        labels = {key: label for key, label, *_ in importlib.reload(tune_report).METRICS}
        assert labels["ee_pos_err_final_m"] == "EE position error, last 7 s mean"
        assert labels["ee_rot_err_final_rad"] == "EE orientation error, last 7 s mean"
    finally:
        monkeypatch.undo()
        importlib.reload(tune_report)


# The [wire] keys that are not a WireConfig field of the same name, and the fields that are
# not a key.
WIRE_KEYS_OF_FIELDS = {"ids": ("sim_system_id", "sim_component_id", "controller_system_id",
                               "controller_component_id"),
                       "signing_key": ("signing_key_file",),
                       "instance": ()}


def _shipped_wire() -> dict:
    from quadarm_sim.tomlcheck import load_toml
    from quadarm_sitl.config.files import BUILTIN
    return load_toml(BUILTIN["run"])["wire"]


def test_the_shipped_run_file_states_every_wire_key():
    from dataclasses import fields
    from quadarm_sitl.config.wire import WireConfig
    keys = {k for f in fields(WireConfig) for k in WIRE_KEYS_OF_FIELDS.get(f.name, (f.name,))}
    assert sorted(keys - set(_shipped_wire())) == []


def test_each_wire_default_of_the_shipped_run_file_is_the_codes():
    """Key by key: the shipped value, alone in a [wire] table, loads as the code's default
    (WireConfig()) does."""
    from quadarm_sim.tomlcheck import Table
    from quadarm_sitl.config.wire import WireConfig, wire_from_table
    differ = {key: value for key, value in _shipped_wire().items()
              if wire_from_table(Table({key: value}, "wire")) != WireConfig()}
    assert differ == {}, "run.toml [wire] differs from the code's defaults"


def test_the_conformance_cases_take_the_wire_defaults():
    from quadarm_sitl.conformance import cases
    from quadarm_sitl.config.wire import wire_from_table
    from quadarm_sim.tomlcheck import Table
    shipped = wire_from_table(Table(_shipped_wire(), "wire"))
    assert cases.REPLY_WINDOW == shipped.realtime_reply_window
    assert cases.PEER_TIMEOUT_S == shipped.peer_timeout_s
