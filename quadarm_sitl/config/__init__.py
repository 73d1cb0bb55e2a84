"""Run configuration: the run file, gain profiles, conditions and scenarios, checked on load.

Every file is TOML with the paper's values as defaults (package data under `data/`);
every error names the file (as given, or `builtin:NAME`), the field and the allowed range
(`ConfigError`), e.g. `run.toml: run.wire.sim_port: 70000 out of range [0, 65535]`.
Values given on the command line are checked on their own first: their errors say
`command line:` instead of a file.

Modules: `files` (builtin names, paths), `profiles` (gains.toml, conditions.toml),
`scenario` (scenarios), `run` (the run file, `RunConfig`), `decisions` (the model
decisions of a run, in words), `wire` and `faults` (the run file's [wire] and [faults]
tables). Everything is importable from here.
"""

from __future__ import annotations

from quadarm_sim.tomlcheck import ConfigError, Table, errors_name_source, load_toml
from quadarm_sim.vehicle import DEFAULT_VEHICLE_TOML, N_JOINTS, VehicleParams, load_vehicle
from quadarm_sitl.config.decisions import config_record, model_decisions
from quadarm_sitl.config.faults import Faults, faults_from_table, merge_tables
from quadarm_sitl.config.files import BUILTIN, DATA, resolve, source_name
from quadarm_sitl.config.profiles import (Conditions, Gains, gains_from_table, load_conditions,
                                          load_gains)
from quadarm_sitl.config.run import (Divergence, RunConfig, SettledBand, check_instance,
                                     load_run_config, shipped_control_rate_hz)
from quadarm_sitl.config.scenario import Scenario, Trajectory, load_scenario
from quadarm_sitl.config.wire import WireConfig, wire_from_table

__all__ = [
    "BUILTIN", "DATA", "DEFAULT_VEHICLE_TOML", "N_JOINTS", "ConfigError", "Conditions",
    "Divergence", "Faults", "Gains", "RunConfig", "Scenario", "SettledBand", "Table", "Trajectory",
    "VehicleParams", "WireConfig", "check_instance", "errors_name_source", "faults_from_table",
    "config_record", "gains_from_table", "load_conditions", "load_gains", "load_run_config",
    "load_scenario", "load_toml", "load_vehicle", "merge_tables", "model_decisions", "resolve",
    "shipped_control_rate_hz", "source_name", "wire_from_table",
]
