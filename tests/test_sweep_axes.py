"""Sweep axes that bring a vehicle: a vehicle axis flies each vehicle's
own gain profile unless the base sets the gains or an axis sweeps them; keys joined by
"+" pair their values. Checked on the flights' files, no flight flown."""

import tomllib

import pytest

from quadarm_sim.tomlcheck import ConfigError
from quadarm_sitl.config import load_gains
from quadarm_sitl.config.files import BUILTIN
from quadarm_sitl.sweeps.spec import load_sweep


def _profile(name):
    return load_gains(name, BUILTIN["gains"])


def flown(tmp_path, text):
    path = tmp_path / "s.toml"
    path.write_text('[sweep]\nname = "s"\n[base]\nscenario = "builtin:short_hop"\n' + text)
    return [(f.values, tomllib.loads(f.files["run.toml"])["vehicle"],
             tomllib.loads(f.files["gains.toml"])["flight"])
            for f in load_sweep(path).flights()]


def test_a_vehicle_axis_flies_each_vehicles_own_profile(tmp_path):
    (_v1, paper, g1), (_v2, pelican, g2) = flown(tmp_path, '[axes]\nvehicle = ["paper", "pelican"]\n')
    assert (paper, pelican) == ("builtin:vehicle", "builtin:pelican")
    assert g1["pitch_kp"] == _profile("default").pitch_kp
    assert g2["pitch_kp"] == _profile("pelican").pitch_kp != g1["pitch_kp"]


@pytest.mark.parametrize("text", [
    'gains = "delay_tolerant"\n[axes]\nvehicle = ["paper", "pelican"]\n',     # set in the base
    '[axes]\nvehicle = ["paper", "pelican"]\n"gains.clik.k" = [40.0]\n',       # swept
])
def test_gains_set_or_swept_stay_the_same_on_every_vehicle(tmp_path, text):
    (_v1, _p, g1), (_v2, _q, g2) = flown(tmp_path, text)   # (the first: in [base])
    assert g1["pitch_kp"] == g2["pitch_kp"]


def test_a_paired_axis_flies_its_pairs_only(tmp_path):
    flights = flown(tmp_path, '[axes]\n"vehicle+gains" = [["paper", "default"], '
                              '["pelican", "delay_tolerant"]]\nseed = [1, 2]\n')
    assert len(flights) == 4
    assert {(v["vehicle+gains"][1], vehicle, g["pitch_kp"]) for v, vehicle, g in flights} == {
        ("default", "builtin:vehicle", _profile("default").pitch_kp),
        ("delay_tolerant", "builtin:pelican", _profile("delay_tolerant").pitch_kp)}


def test_a_pair_of_the_wrong_length_names_the_row(tmp_path):
    with pytest.raises(ConfigError, match=r"sweep\.axes\.vehicle\+gains\[1\]: must be a list "
                                          r"of 2 values, one for each of vehicle, gains"):
        flown(tmp_path, '[axes]\n"vehicle+gains" = [["paper", "default"], ["pelican"]]\n')


def _scenarios(tmp_path, base: str, axes: str) -> list[dict]:
    path = tmp_path / "w.toml"
    path.write_text(f'[sweep]\nname = "w"\n[base]\nscenario = "{base}"\n[axes]\n{axes}')
    return [tomllib.loads(f.files["scenario.toml"]) for f in load_sweep(path).flights()]


def test_a_scenario_axis_sets_the_world_keys_of_the_flights_scenario(tmp_path):
    """Wind speed (one component of a vector, by index), gust intensity (a whole list)
    and payload mass: each flight's scenario.toml carries its value, the rest untouched."""
    flights = _scenarios(tmp_path, "builtin:hover_in_gusts",
                         '"scenario.wind.changes.0.to_world_m_s.0" = [1.0, 3.0]\n'
                         '"scenario.wind.gusts.intensity_m_s" = [[0.5, 0.5, 0.25]]\n')
    assert [f["wind"]["changes"][0]["to_world_m_s"] for f in flights] == [[1.0, 0.0, 0.0],
                                                                          [3.0, 0.0, 0.0]]
    assert all(f["wind"]["gusts"]["intensity_m_s"] == [0.5, 0.5, 0.25] for f in flights)
    assert all(f["wind"]["gusts"]["length_scale_m"] == [15.0, 7.5, 1.0] for f in flights)
    masses = _scenarios(tmp_path, "builtin:pick_and_place",
                        '"scenario.payload.mass_kg" = [0.1, 0.3]\n')
    assert [f["payload"]["mass_kg"] for f in masses] == [0.1, 0.3]


@pytest.mark.parametrize("axes, pattern", [
    ('"scenario.wind.mean_world_m_s.3" = [1.0]', r"scenario\.wind\.mean_world_m_s\.3: '3' is "
                                                   r"not an index of a list of 3"),
    ('"scenario.payload.mass_kg" = [-1.0]',
     r"sweep\.axes\.scenario\.payload\.mass_kg = -1\.0: scenario\.payload\.mass_kg"),
    ('"scenario.wind.gust" = [1.0]', r"unknown field\(s\) scenario\.wind\.gust"),
])
def test_a_bad_scenario_axis_is_named_when_the_sweep_loads(tmp_path, axes, pattern):
    with pytest.raises(ConfigError, match=pattern):
        _scenarios(tmp_path, "builtin:pick_and_place" if "payload" in axes
                   else "builtin:hover_in_gusts", axes + "\n")
