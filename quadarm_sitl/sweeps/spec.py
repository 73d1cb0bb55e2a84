"""Sweep files (docs/sweeps.md): a base run and the axes swept over it, made into flights.

A flight is a folder of files that `quadarm-sitl run --config run.toml` flies on its own:
`run.toml` (the base run with the flight's values; its gains profile `flight` in
`gains.toml` beside it) and, when the base names a file of its own, `scenario.toml` /
`vehicle.toml` copied in. The engine ships those texts to wherever the flight runs, so a
cluster node needs the package, not the sweep's files. The flight's id is a hash of its
files and its transport: the same sweep file gives the same flights (resumable).

Axes (table [axes]; dotted keys or nested tables): a list is a grid axis, every value
flown; `{range = [a, b]}` is the grid of the integers a..b; `{uniform = [lo, hi]}`,
`{loguniform = [lo, hi]}`, `{randint = [a, b]}` and `{choice = [...]}` are random axes,
drawn `samples` times from the sweep's own seed. The flights are the grid's product times
the draws. Keys joined by "+" pair their values: `"vehicle+gains" = [["paper", "default"],
["pelican", "delay_tolerant"]]` flies two flights, not four. A vehicle axis (by name)
flies each vehicle's own gain profile unless the base sets `gains` or an axis sweeps
them. Keys: `seed`, `scenario`, `vehicle`, `conditions`, `gains` (a profile name),
`plant_rate_hz`, `gains.NAME` (one gain of the profile, or a group: `attitude.kp` sets
pitch_kp and roll_kp), `faults.KEY` (a `--fault` key), `divergence.KEY`, `wire.KEY`,
`scenario.KEY` (a dotted key of the scenario's file, a number indexing a list:
`scenario.wind.mean_world_m_s.0`, `scenario.payload.mass_kg`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from quadarm_sim.tomlcheck import (ConfigError, Table, did_you_mean, errors_name_source,
                                   load_toml, parse_toml, shown)

from quadarm_sitl.code_version import code_version
from quadarm_sitl.config import Gains, gains_from_table, load_gains, load_scenario, resolve
from quadarm_sitl.config.files import BUILTIN, VEHICLES

TRANSPORTS = ("inproc", "wire")
MODES = ("lockstep", "realtime")
RANDOM = ("uniform", "loguniform", "randint", "choice")
GRID = ("range",)
# Gain groups: one swept value set on each gain of the group.
GAIN_GROUPS = {
    "attitude.kp": ("pitch_kp", "roll_kp"), "attitude.kv": ("pitch_kv", "roll_kv"),
    "position.kp": ("position_kp",), "position.kv": ("position_kv",),
    "yaw.kp": ("yaw_kp",), "yaw.kv": ("yaw_kv",),
    "arm.kp": ("arm_kp",), "arm.kv": ("arm_kv",), "clik.k": ("clik_gain",),
}
RUN_KEYS = ("seed", "scenario", "vehicle", "conditions", "gains", "plant_rate_hz")
RUN_TABLES = ("faults", "divergence", "wire")
FLIGHT_PROFILE = "flight"


@dataclass(frozen=True)
class Axis:
    key: str
    kind: str                     # "list", "range" or one of RANDOM
    spec: Any

    def grid_values(self) -> list:
        if self.kind == "list":
            return list(self.spec)
        lo, hi = self.spec
        return list(range(lo, hi + 1))

    def draw(self, rng: np.random.Generator):
        if self.kind == "uniform":
            return float(rng.uniform(*self.spec))
        if self.kind == "loguniform":
            lo, hi = self.spec
            return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
        if self.kind == "randint":
            return int(rng.integers(self.spec[0], self.spec[1] + 1))
        return self.spec[int(rng.integers(len(self.spec)))]


@dataclass(frozen=True)
class Flight:
    """One flight of a sweep: its swept values, its files, how it is flown."""
    values: dict
    files: dict                   # name -> TOML text; run.toml names the others
    transport: str
    mode: str
    log: bool
    id: str = field(default="")

    @staticmethod
    def make(values: dict, files: dict, transport: str, mode: str, log: bool) -> "Flight":
        blob = json.dumps({"files": files, "transport": transport, "mode": mode,
                           "code": code_version()}, sort_keys=True)   # which code flies it
        fid = hashlib.sha1(blob.encode()).hexdigest()[:12]
        return Flight(values, files, transport, mode, log, fid)


@dataclass(frozen=True)
class Sweep:
    name: str
    transport: str
    mode: str
    log: bool
    samples: int
    sample_seed: int
    base: dict                    # the run file's table, resolved (see base_run)
    axes: tuple[Axis, ...]
    source: str
    gains_given: bool = False     # the base sets `gains`: a vehicle axis keeps them
    gains_where: str = "sweep.axes.gains."   # how an error names a swept gain (tune: its own)
    stability_axes: tuple[str, ...] = ()    # the report's stability figure: these two axes

    def gains_fixed(self) -> bool:
        """The gains are set or swept: a vehicle axis does not bring its own profile."""
        return self.gains_given or any(
            k == "gains" or k.startswith("gains.") for a in self.axes for k in a.key.split("+"))

    def flights(self) -> list[Flight]:
        grid = [a for a in self.axes if a.kind in ("list", "range")]
        draws = [a for a in self.axes if a.kind in RANDOM]
        rng = np.random.default_rng(self.sample_seed)
        drawn = [{a.key: a.draw(rng) for a in draws} for _ in range(self.samples if draws
                                                                     else 1)]
        out = []
        for point in itertools.product(*(a.grid_values() for a in grid)):
            for sample in drawn:
                values = {**dict(zip((a.key for a in grid), point)), **sample}
                out.append(flight_for(self, values))
        return out


def unpaired(values: dict) -> dict:
    """A paired axis's value (key "vehicle+gains", value ["pelican", "pelican"]) as one
    value per key."""
    out = {}
    for key, value in values.items():
        if "+" in key:
            out.update(zip(key.split("+"), value))
        else:
            out[key] = value
    return out


def load_sweep(path) -> Sweep:
    with errors_name_source(str(path)):
        return _sweep_from_file(Path(path))


def _sweep_from_file(path: Path) -> Sweep:
    root = Table(load_toml(path), "sweep")
    s = Table(root.raw("sweep", {}), "sweep")       # its keys are sweep.KEY, as the file's
    name = s.string("name", path.stem)
    transport = s.string("transport", "inproc", choices=TRANSPORTS)
    mode = s.string("mode", "lockstep", choices=MODES)
    log = s.boolean("log", False)
    samples = s.integer("samples", 1, lo=1, hi=100000)
    sample_seed = s.integer("sample_seed", 0, lo=0, hi=2**32 - 1)
    stability = s.raw("stability_axes", [])
    s.done()
    base_table = root.table("base")
    gains_given = base_table.has("gains")
    base = base_run(base_table, path.parent)
    axes = tuple(_axes(root.raw("axes", {}), "sweep.axes"))
    root.done()
    keys = [a.key for a in axes]
    if not (isinstance(stability, list) and (not stability or (
            len(stability) == 2 and all(k in keys for k in stability)))):
        raise ConfigError(f"sweep.stability_axes: must be two of the axes ({', '.join(keys)}), "
                          f"got {stability!r}")
    sweep = Sweep(name, transport, mode, log, samples, sample_seed, base, axes, str(path),
                  gains_given, stability_axes=tuple(stability))
    _check_flights(sweep)
    return sweep


def base_run(t: Table, folder: Path) -> dict:
    """The base run: a run file's keys (vehicle also by name: paper, pelican), with the
    files it names read in, so that every flight carries them. Errors name the keys by
    the table's own path (sweep.base, tune.base)."""
    data = t.contents()
    known = RUN_KEYS + RUN_TABLES + ("gains_file",)
    unknown = sorted(set(data) - set(known))
    if unknown:
        named = ", ".join(f"{t.path}.{k}{did_you_mean(k, known, t.path + '.')}" for k in unknown)
        raise ConfigError(f"{t.path}: unknown field(s) {named} (a run file's keys: "
                          f"{', '.join(known)})")
    data.setdefault("scenario", "builtin:paper_helix")
    data.setdefault("vehicle", "paper")
    data.setdefault("gains_file", "builtin:gains")
    for key in ("scenario", "vehicle", "gains_file"):
        if not isinstance(data[key], str):
            raise ConfigError(f"{t.path}.{key}: must be a string, got {data[key]!r}")
    _check_vehicle_name(f"{t.path}.vehicle", data["vehicle"], folder)
    if data["vehicle"] in VEHICLES:
        ref, profile = VEHICLES[data["vehicle"]]
        data["vehicle"] = ref
        data.setdefault("gains", profile or "default")
    data.setdefault("gains", "default")
    data["folder"] = str(folder)
    return data


def _check_vehicle_name(where: str, vehicle, folder: Path) -> None:
    """A vehicle is a name (paper, pelican), builtin:NAME or a file: a word that is none of
    them is a name misspelt, not a path that cannot be read."""
    if not isinstance(vehicle, str) or vehicle in VEHICLES or vehicle.startswith("builtin:"):
        return
    path = Path(vehicle) if Path(vehicle).is_absolute() else folder / vehicle
    if not path.exists() and "/" not in vehicle and not vehicle.endswith(".toml"):
        raise ConfigError(f"{where}: {vehicle!r} is not a vehicle: a name "
                          f"({', '.join(VEHICLES)}){did_you_mean(vehicle, VEHICLES)}, "
                          "builtin:NAME or a vehicle file")


def _axes(node, where: str):
    if not isinstance(node, dict):
        raise ConfigError(f"{where}: must be a table of axes")
    for key, value in node.items():
        name = f"{where}.{key}"
        axis_key = name.removeprefix("sweep.axes.")
        if isinstance(value, list):
            if not value:
                raise ConfigError(f"{name}: an empty list flies nothing")
            if "+" in axis_key:
                _check_pairs(name, axis_key, value)
            yield Axis(axis_key, "list", tuple(value))
        elif isinstance(value, dict) and len(value) == 1 and next(iter(value)) in RANDOM + GRID:
            kind, spec = next(iter(value.items()))
            yield Axis(axis_key, kind, _axis_spec(name, kind, spec))
        elif isinstance(value, dict) and (axis_key not in RUN_KEYS or axis_key == "gains"):
            yield from _axes(value, name)
        else:
            raise ConfigError(f"{name}: must be a list of values or a table with one of "
                              f"{', '.join(GRID + RANDOM)}, got {value!r}")


def _check_pairs(name: str, key: str, values: list) -> None:
    """A paired axis ("vehicle+gains" = [["paper", "default"], ["pelican", "pelican"]]):
    each value a list of one value per key."""
    n = len(key.split("+"))
    for i, v in enumerate(values):
        if not isinstance(v, list) or len(v) != n:
            raise ConfigError(f"{name}[{i}]: must be a list of {n} values, one for each of "
                              f"{', '.join(key.split('+'))}; got {v!r}")


def _axis_spec(name: str, kind: str, spec):
    if kind == "choice":
        if not isinstance(spec, list) or not spec:
            raise ConfigError(f"{name}.choice: must be a non-empty list")
        return tuple(spec)
    ok = isinstance(spec, list) and len(spec) == 2 and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in spec)
    if kind in ("range", "randint"):
        ok = ok and all(isinstance(v, int) for v in spec)
    if not ok or spec[0] > spec[1] or (kind == "loguniform" and spec[0] <= 0):
        what = "two integers [a, b], a <= b" if kind in ("range", "randint") else \
            "two numbers [lo, hi], lo <= hi" + (", lo > 0" if kind == "loguniform" else "")
        raise ConfigError(f"{name}.{kind}: must be {what}, got {spec!r}")
    return tuple(spec)


# -- a flight's files ----------------------------------------------------------------------
def flight_for(sweep: Sweep, values: dict) -> Flight:
    """The flight of the sweep's base with `values` (axis key -> value)."""
    run = {k: v for k, v in sweep.base.items() if k != "folder"}
    gain_values, scenario_values = {}, {}
    for key, value in unpaired(values).items():
        if key.startswith("gains."):
            gain_values[key.removeprefix("gains.")] = value
        elif key.startswith("scenario."):
            scenario_values[key.removeprefix("scenario.")] = value
        elif key == "vehicle" and value not in VEHICLES:
            _check_vehicle_name("sweep.axes.vehicle", value, Path(sweep.base["folder"]))
            _set(run, key, value)
        elif key == "vehicle":
            run["vehicle"], profile = VEHICLES[value]
            if not sweep.gains_fixed():        # each vehicle flies its own profile
                run["gains"] = profile or "default"
        else:
            _set(run, key, value)
    files = {}
    folder = Path(sweep.base["folder"])
    scenario_ref = run["scenario"]
    for key, name in (("scenario", "scenario.toml"), ("vehicle", "vehicle.toml")):
        ref = run[key]
        if not ref.startswith("builtin:"):
            path = Path(ref) if Path(ref).is_absolute() else folder / ref
            try:
                files[name] = path.read_text()
            except OSError as exc:
                where = "sweep.axes" if key in unpaired(values) else "sweep.base"
                raise ConfigError(f"{where}.{key} = {shown(ref)}: cannot be read "
                                  f"({exc.strerror})") from None
            run[key] = name
    if scenario_values:
        files["scenario.toml"] = scenario_with(scenario_ref, files.get("scenario.toml"),
                                               scenario_values)
        run["scenario"] = "scenario.toml"
    gains = profile_with(run, folder, gain_values, sweep.gains_where)
    run["gains_file"], run["gains"] = "gains.toml", FLIGHT_PROFILE
    if sweep.transport == "wire":
        run.setdefault("wire", {})
        run["wire"] = {**run["wire"], "cpu_affinity": "off"}    # pairs side by side
    files["gains.toml"] = tomli_w.dumps({FLIGHT_PROFILE: dataclasses.asdict(gains)})
    files["run.toml"] = tomli_w.dumps(run)
    return Flight.make(values, files, sweep.transport, sweep.mode, sweep.log)


def scenario_with(ref: str, text: str | None, values: dict) -> str:
    """The scenario (`ref`, builtin:NAME, or the file's `text`) with `values` set: dotted
    keys of its TOML ("wind.mean_world_m_s", "payload.mass_kg"), a number indexing a list
    ("wind.mean_world_m_s.0": one component). Checked as a scenario file is; an error
    names the axes it comes from."""
    data = parse_toml(BUILTIN[ref.removeprefix("builtin:")].read_text() if text is None
                      else text, ref)
    made = []                     # the tables the axes make: the base scenario has none
    for key, value in values.items():
        where = f"sweep.axes.scenario.{key}"
        *parents, last = key.split(".")
        node = data
        for i, part in enumerate(parents):
            if isinstance(node, dict) and part not in node:
                made.append(".".join(parents[:i + 1]))
            node = _child(node, part, where)
        if isinstance(node, list):
            _child(node, last, where)           # the index must exist
            node[int(last)] = value
        else:
            node[last] = value
    out = tomli_w.dumps(data)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "scenario.toml"
        path.write_text(out)
        try:
            load_scenario(path)
        except ConfigError as exc:
            raise ConfigError(_naming_the_axes(str(exc).removeprefix(f"{path}: "), ref,
                                               values, made)) from None
    return out


def _naming_the_axes(error: str, ref: str, values: dict, made: list[str]) -> str:
    """A scenario error ("scenario.surface.point_world_m: missing (required)") led by the
    axes it comes from: those that set a key of the failing field's table, else all, and
    why when the table is one the axes made."""
    field = error.split(":")[0].removeprefix("scenario.")
    axes = [k for k in values if k.split(".")[0] == field.split(".")[0]] or list(values)
    named = ", ".join(f"sweep.axes.scenario.{k} = {shown(values[k])}" for k in axes)
    tables = [t for t in made if field.startswith(f"{t}.") and field not in values]
    why = (f" ({ref} has no [{max(tables, key=len)}]: the sweep makes one of the swept keys "
           "alone; give the table in the base scenario)" if tables else "")
    return f"{named}: {error}{why}"


def _child(node, part: str, where: str):
    if isinstance(node, list):
        if not part.isdigit() or int(part) >= len(node):
            raise ConfigError(f"{where}: {part!r} is not an index of a list of {len(node)}")
        return node[int(part)]
    return node.setdefault(part, {})


def _set(run: dict, key: str, value) -> None:
    parts = key.split(".")
    if parts[0] not in RUN_KEYS + RUN_TABLES or (parts[0] in RUN_KEYS and len(parts) > 1) \
            or (parts[0] in RUN_TABLES and len(parts) == 1):
        raise ConfigError(f"sweep.axes.{key}: not a swept key"
                          f"{did_you_mean(parts[0], RUN_KEYS + RUN_TABLES)} (seed, scenario, "
                          "vehicle, conditions, gains, plant_rate_hz, gains.NAME, faults.KEY, "
                          "divergence.KEY, wire.KEY)")
    node = run
    for p in parts[:-1]:
        node[p] = dict(node.get(p, {}))
        node = node[p]
    node[parts[-1]] = value


def base_profile(run: dict, folder: Path) -> dict:
    """The gains profile a run names (`gains` of `gains_file`), gain name -> value."""
    return dataclasses.asdict(load_gains(run["gains"], resolve(run["gains_file"], folder)))


def profile_with(run: dict, folder: Path, values: dict,
                 where: str = "sweep.axes.gains.") -> Gains:
    """The run's profile with `values` (gain or group -> value), checked as a gains file's
    profile; an unknown gain is named `where` + its key."""
    gains = base_profile(run, folder)
    for key, value in values.items():
        for name in GAIN_GROUPS.get(key, (key,)):
            if name not in gains:
                raise ConfigError(f"{where}{key}: not a gain"
                                  f"{did_you_mean(key, [*gains, *GAIN_GROUPS])} (gains: "
                                  f"{', '.join(gains)}; groups: {', '.join(GAIN_GROUPS)})")
            gains[name] = value
    try:
        return gains_from_table(Table(gains, "gains"))
    except ConfigError as exc:     # named as the sweep (or tune) file names the gain
        raise ConfigError(where + str(exc).removeprefix("gains."), exc.source) from None


def _check_flights(sweep: Sweep) -> None:
    """Build every flight's run configuration once here, so that a bad value stops the
    sweep before it starts, with the axis named."""
    import tempfile

    from quadarm_sitl.config import load_run_config
    flights = sweep.flights()
    if not flights:
        raise ConfigError("sweep: no flights (an axis with no values?)")
    with tempfile.TemporaryDirectory() as tmp:
        for flight in flights:
            folder = write_flight_files(flight, Path(tmp) / flight.id).parent
            try:
                load_run_config(folder / "run.toml")
            except ConfigError as exc:
                values = ", ".join(f"{k} = {shown(v)}" for k, v in flight.values.items())
                raise ConfigError(f"sweep.axes: the flight {values}: "
                                  f"{_as_the_sweep_names_it(exc, folder, sweep, flight)}") from None


def _as_the_sweep_names_it(exc: ConfigError, folder: Path, sweep: Sweep, flight: Flight) -> str:
    """A flight's error naming its file as the sweep gives it: a copy in the flight's
    folder by the vehicle or scenario file it copies, the flight's run file (the base
    with the axes) by no file at all."""
    if exc.source is None or Path(exc.source).parent != folder:
        return str(exc)
    given = {**sweep.base, **unpaired(flight.values)}
    copied = {"vehicle.toml": given["vehicle"], "scenario.toml": given["scenario"]}
    error = str(exc).removeprefix(f"{exc.source}: ")
    name = Path(exc.source).name
    return f"{copied[name]}: {error}" if name in copied else error


def write_flight_files(flight: Flight, folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in flight.files.items():
        (folder / name).write_text(text)
    return folder / "run.toml"

