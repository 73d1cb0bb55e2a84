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


# The options of `run` that are not run options: its own, and --gcs / --live (with their
# internal --gcs-fd / --live-fd), which `run --transport wire` hands the simulator itself
# (through the relays out of the network namespace: commands/flight.py, _run_wire).
RUN_ONLY = {"help", "transport", "summary", "trace", "log", "no_log", "quiet",
            "gcs", "gcs_fd", "live", "live_host", "live_fd"}


def _given_value(option) -> list[str]:
    """A value for `option` that is not its default, as a user types it."""
    spec = option.spec
    if spec.get("action") == "store_true":
        return [option.flag]
    if spec.get("action") == "append":
        return [option.flag, "udp.loss=0.05", option.flag, "can.loss=0.03"]
    if "choices" in spec:
        return [option.flag, next(c for c in spec["choices"] if c != spec.get("default"))]
    if spec.get("type") is not None:
        return [option.flag, "3"]
    return [option.flag, f"given-{option.dest}"]


def _subparser(command: str):
    from quadarm_sitl.cli import build_parser
    sub = next(a for a in build_parser()._subparsers._group_actions if a.choices)
    return sub.choices[command]


def test_every_option_of_run_is_a_run_option_or_run_alone():
    from quadarm_sitl.commands.options import RUN_OPTIONS
    options = {a.dest for a in _subparser("run")._actions}
    assert sorted(options - RUN_ONLY - {o.dest for o in RUN_OPTIONS}) == []
    for command in ("sim", "controller"):
        dests = {a.dest for a in _subparser(command)._actions}
        assert sorted({o.dest for o in RUN_OPTIONS} - dests) == [], command


def test_every_run_option_given_reaches_the_simulator_and_the_controller():
    """`run` given every run option: the command lines it starts the simulator and the
    controller with (commands/flight.py, _run_wire) read back by their own parsers."""
    from quadarm_sitl.cli import build_parser
    from quadarm_sitl.commands.options import RUN_OPTIONS, common_argv, controller_argv
    parser = build_parser()
    given = parser.parse_args(["run", *[a for o in RUN_OPTIONS for a in _given_value(o)]])
    children = {"sim": parser.parse_args(["sim", *common_argv(given)]),
                "controller": parser.parse_args(["controller", *common_argv(given),
                                                 *controller_argv(given)])}
    for option in RUN_OPTIONS:
        for child in (("sim", "controller") if option.to == "both" else (option.to,)):
            assert getattr(children[child], option.dest) == getattr(given, option.dest), \
                (option.flag, child)


def test_no_tick_is_written_as_a_number():
    """The control tick is the shipped conditions' (config.shipped_control_rate_hz, or a
    flight's own RunConfig.dt_s): no 4 ms or 250 Hz literal stands for it in the package
    or in the real-time gate."""
    import re
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    tick = re.compile(r"\b0\.004\b|\b4e-3\b|\b1\.?0? ?/ ?250\b|[\"']control_rate_hz[\"'], 250")
    files = [*sorted((root / "quadarm_sitl").rglob("*.py")), root / "tests" / "realtime_pace.py"]
    found = [f"{p.relative_to(root)}:{n}" for p in files
             for n, line in enumerate(p.read_text().splitlines(), 1) if tick.search(line)]
    assert found == []
