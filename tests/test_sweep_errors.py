"""Sweep and tune files speak one dialect: an error names the file and
the key as the file has it (no doubled prefix), a misspelt key or vehicle name gets its
nearest known name, a vehicle typo is not taken for a path, and tune's errors name tune's
own keys. Loaded only: nothing flies."""

import pytest

from quadarm_sim.tomlcheck import ConfigError
from quadarm_sitl.sweeps.spec import load_sweep
from quadarm_sitl.sweeps.tune import load_tune

TUNE_TAIL = '[objective]\nee_pos_err_max_m = 0.04\n'
KP = '[params]\nposition_kp = {uniform = [1.0, 8.0]}\n'


@pytest.mark.parametrize("text, pattern", [
    ('[sweep]\nnmae = "x"\n[axes]\nseed = [1]\n',
     r"^s\.toml: sweep: unknown field\(s\) sweep\.nmae \(did you mean sweep\.name\?\)$"),
    ('[base]\nvehicle = "pelicna"\n[axes]\nseed = [1]\n',
     r"^s\.toml: sweep\.base\.vehicle: 'pelicna' is not a vehicle: a name \(paper, pelican\) "
     r"\(did you mean pelican\?\)"),
    ('[axes]\nvehicle = ["paper", "pelcan"]\n',
     r"^s\.toml: sweep\.axes\.vehicle: 'pelcan' is not a vehicle"),
    ('[base]\nscenarios = "builtin:short_hop"\n[axes]\nseed = [1]\n',
     r"^s\.toml: sweep\.base: unknown field\(s\) sweep\.base\.scenarios "
     r"\(did you mean sweep\.base\.scenario\?\)"),
    ('[axes]\nseeds = [1]\n',
     r"^s\.toml: sweep\.axes\.seeds: not a swept key \(did you mean seed\?\)"),
    ('[axes]\n"gains.pitch_kpp" = [1.0]\n',
     r"^s\.toml: sweep\.axes\.gains\.pitch_kpp: not a gain \(did you mean pitch_kp\?\)"),
    ('[axes]\n"gains.position_kp" = [-1.0]\n',
     r"^s\.toml: sweep\.axes\.gains\.position_kp: -1\.0 out of range"),
])
def test_sweep_file_errors(tmp_path, text, pattern):
    (tmp_path / "s.toml").write_text(text)
    with pytest.raises(ConfigError, match=pattern):
        load_sweep("s.toml")           # the tests run in tmp_path (conftest)


@pytest.mark.parametrize("text, pattern", [
    ('[tune]\ntrails = 3\n' + TUNE_TAIL + KP,
     r"^t\.toml: tune: unknown field\(s\) tune\.trails \(did you mean tune\.trials\?\)$"),
    ('[tune]\nseeds = [1]\nfresh_seeds = [1]\n' + TUNE_TAIL + KP,
     r"^t\.toml: tune\.fresh_seeds: \[1\] are also tuning seeds"),
    ('[base]\nscenarios = "builtin:short_hop"\n' + TUNE_TAIL + KP,
     r"^t\.toml: tune\.base: unknown field\(s\) tune\.base\.scenarios "
     r"\(did you mean tune\.base\.scenario\?\)"),
    ('[base]\nvehicle = "pelicn"\n' + TUNE_TAIL + KP,
     r"^t\.toml: tune\.base\.vehicle: 'pelicn' is not a vehicle"),
    (TUNE_TAIL + '[params]\nposition_kpp = {uniform = [1.0, 8.0]}\n',
     r"^t\.toml: tune\.params\.position_kpp: not a gain \(did you mean position_kp\?\)"),
    (TUNE_TAIL + '[params]\nposition_kp = {uniform = [-8.0, -1.0]}\n',
     r"^t\.toml: tune\.params\.position_kp: -8\.0 out of range"),
])
def test_tune_file_errors(tmp_path, text, pattern):
    (tmp_path / "t.toml").write_text(text)
    with pytest.raises(ConfigError, match=pattern):
        load_tune("t.toml")
