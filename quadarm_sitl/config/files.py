"""Where configuration files are: the packaged ones (`builtin:NAME`) and user paths."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from quadarm_sim.tomlcheck import ConfigError, did_you_mean
from quadarm_sim.vehicle import DEFAULT_VEHICLE_TOML, PELICAN_VEHICLE_TOML

DATA = resources.files("quadarm_sitl") / "data"
BUILTIN = {
    "vehicle": DEFAULT_VEHICLE_TOML,          # the paper's vehicle (docs/vehicles.md)
    "pelican": PELICAN_VEHICLE_TOML,          # a physical Pelican (RotorS body and rotors)
    "gains": DATA / "gains.toml",
    "conditions": DATA / "conditions.toml",
    "run": DATA / "run.toml",
}
# --vehicle NAME (and a sweep's vehicle): the vehicle file and the gain profile that goes
# with it when no gains are given (None: the run file's). Anything else is a TOML path.
VEHICLES = {
    "paper": ("builtin:vehicle", None),
    "pelican": ("builtin:pelican", "pelican"),   # profile `pelican` of the gains file
}
SCENARIOS = DATA / "scenarios"
# The built-in scenarios: every file of data/scenarios, by its name without .toml.
BUILTIN_SCENARIOS = sorted(f.name.removesuffix(".toml") for f in SCENARIOS.iterdir()
                           if f.name.endswith(".toml"))
BUILTIN.update({name: SCENARIOS / f"{name}.toml" for name in BUILTIN_SCENARIOS})


def source_name(source) -> str:
    """How an error names a configuration file: `builtin:NAME` for the packaged ones, else
    the path as given."""
    for name, builtin in BUILTIN.items():
        if source == builtin:
            return f"builtin:{name}"
    return str(source)


def resolve(ref: str, base: Path | None):
    """The file a run file's reference names: a builtin, or a path (relative ones against
    the run file's folder `base`)."""
    if ref.startswith("builtin:"):
        name = ref.removeprefix("builtin:")
        if name not in BUILTIN:
            raise ConfigError(f"unknown builtin {ref!r}{did_you_mean(name, BUILTIN, 'builtin:')}; "
                              f"known: {', '.join(BUILTIN)}")
        return BUILTIN[name]
    path = Path(ref)
    return path if path.is_absolute() or base is None else base / path
