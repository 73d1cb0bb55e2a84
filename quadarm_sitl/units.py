"""The unit a key's name ends in, by the naming of the configuration and the summary
(`delay_s`, `plant_rate_hz`, `mass_kg`, `stiffness_n_m`, `wind_speed_max_m_s`,
`joint_torque_max_nm`): the reports' labels read it here."""

from __future__ import annotations

# suffix -> unit; the longest suffix a name ends in is its unit (`_m_s` before `_s`)
SUFFIX_UNITS = {
    "_m_s3": "m/s³", "_rad_s3": "rad/s³", "_m_s2": "m/s²", "_rad_s2": "rad/s²",
    "_n_s2_m2": "N s²/m²", "_n_s_m": "N s/m", "_n_s": "N s", "_kg_m2": "kg m²",
    "_n_m": "N/m", "_nm": "N m", "_m_s": "m/s", "_rad_s": "rad/s", "_hz": "Hz",
    "_ms": "ms", "_kg": "kg", "_m": "m", "_rad": "rad", "_n": "N", "_s": "s",
}
_LONGEST_FIRST = sorted(SUFFIX_UNITS, key=len, reverse=True)


def unit_suffix(name: str) -> str:
    """The unit suffix `name` ends in ("_m_s" of "wind_speed_max_m_s"), "" for none."""
    return next((s for s in _LONGEST_FIRST if name.endswith(s)), "")


def unit_of(name: str) -> str:
    """The unit of a key by its name's suffix ("m/s" for "wind_speed_max_m_s"), "" for a
    name without one."""
    suffix = unit_suffix(name)
    return SUFFIX_UNITS[suffix] if suffix else ""
