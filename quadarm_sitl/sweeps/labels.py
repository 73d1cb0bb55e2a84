"""A swept key as a figure's axis label (quadarm_sitl.sweeps.report): a readable name and
its unit, from the key's name (docs/sweeps.md, "`[axes]`"): `gains.attitude.kp` is "gain
attitude kp [1/s²]", `faults.udp.delay_s` "fault UDP delay [s]"."""

from __future__ import annotations

from quadarm_sitl.units import unit_of, unit_suffix

# the run keys and the tables of the keys, read
AXIS_NAMES = {"seed": "seed", "scenario": "scenario", "vehicle": "vehicle",
              "conditions": "conditions", "gains": "gain profile", "plant_rate_hz": "plant rate"}
TABLE_NAMES = {"gains": "gain", "faults": "fault", "divergence": "divergence limit",
               "wire": "wire", "scenario": "scenario"}
# the gains' units by the end of their names: the laws (16), (19)-(29) are accelerations
# (velocities for the CLIK), so a kp acts on an error in 1/s^2, a kv on its rate in 1/s,
# an integral gain ki on its integral in 1/s^3; the CLIK's K in 1/s
GAIN_UNITS = (("kp", "1/s²"), ("kv", "1/s"), ("ki", "1/s³"), ("clik_gain", "1/s"),
              ("clik.k", "1/s"))
# fault keys without a unit suffix that are probabilities (of each message)
PROBABILITIES = ("loss", "duplicate", "reorder")
WORDS = {"udp": "UDP", "can": "CAN", "ee": "EE", "clik": "CLIK", "pos": "position",
         "rot": "orientation", "err": "error"}


def axis_label(key: str) -> str:
    """A swept key as an axis label: a readable name and its unit, "gain attitude kp
    [1/s²]" for `gains.attitude.kp`, "fault UDP delay [s]" for `faults.udp.delay_s`,
    "scenario wind mean world[0] [m/s]" for `scenario.wind.mean_world_m_s.0`; paired
    keys ("vehicle+gains") joined by " + "; no unit for a category or a count."""
    if "+" in key:
        return " + ".join(axis_label(k) for k in key.split("+"))
    if key in AXIS_NAMES:
        unit = unit_of(key)
        return AXIS_NAMES[key] + (f" [{unit}]" if unit else "")
    table, _dot, rest = key.partition(".")
    parts = rest.split(".") if rest else [table]
    index = f"[{parts.pop()}]" if len(parts) > 1 and parts[-1].isdigit() else ""
    name = parts[-1]
    stem = name[:len(name) - len(unit_suffix(name))]
    words = [WORDS.get(w, w) for part in (*parts[:-1], stem) for w in part.split("_")]
    unit = unit_of(name) or _unit_without_suffix(table, ".".join(parts))
    prefix = [TABLE_NAMES.get(table, table)] if rest else []
    return " ".join([*prefix, *words]) + index + (f" [{unit}]" if unit else "")


def _unit_without_suffix(table: str, name: str) -> str:
    """The unit of a key whose name has no unit suffix: a gain's by its kind, a fault's
    probability; "" when none is known."""
    if table == "gains":
        return next((unit for end, unit in GAIN_UNITS if name.endswith(end)), "")
    if table == "faults" and name.rpartition(".")[2] in PROBABILITIES:
        return "probability"
    return ""
