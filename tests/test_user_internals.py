"""A controller's own internals: any named floats and arrays its
`internals()` returns are logged in process and over the wire (SPEC.md: DEBUG_FLOAT_ARRAY
array_id 2, its layout announced by STATUSTEXT), listed by `analyze` and plotted with
--plot-internals; values that are not numbers, and names that are not identifiers, are
left out."""

import subprocess
import sys
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from netns import have_netns
from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.flightlog.reader import read_log
from quadarm_sitl.flightlog.recorder import JSON_CHANNELS

CONTROLLER = f"{Path(__file__).with_name('internals_controller.py')}:WithInternals"
CLI = [sys.executable, "-m", "quadarm_sitl.cli"]


def fly(tmp_path, transport):
    log = tmp_path / f"{transport}.mcap"
    proc = subprocess.run([*CLI, "run", "--transport", transport, "--controller", CONTROLLER,
                           "--scenario", "builtin:short_hop", "--quiet", "--log", str(log)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode in (0, 5), proc.stdout + proc.stderr
    return log


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("internals")
    return {"inproc": fly(tmp, "inproc"),
            **({"wire": fly(tmp, "wire")} if have_netns() else {})}


def _internals(log):
    return [(t, d) for t, d in read_log(log).topic(T.INTERNALS)]


@pytest.mark.parametrize("transport", ["inproc", "wire"])
def test_every_named_value_is_logged(logs, transport):
    if transport not in logs:
        pytest.skip("no private network namespace here")
    rows = _internals(logs[transport])
    assert len(rows) == 1000                               # one per answered tick
    schema = JSON_CHANNELS[T.INTERNALS][1]
    for _t, d in rows:
        assert set(d) == {"t_s", "thrust_sum", "tau", "t_twice"}
        assert len(d["tau"]) == 5
        jsonschema.validate(d, schema)
    t = np.array([t for t, _d in rows]) * 1e-9
    np.testing.assert_allclose([d["t_twice"] for _t, d in rows], 2 * t, rtol=1e-6)


def test_over_the_wire_they_are_the_in_process_values_within_the_wires_quantisation(logs):
    if "wire" not in logs:
        pytest.skip("no private network namespace here")
    a, b = _internals(logs["inproc"]), _internals(logs["wire"])
    assert [t for t, _d in a] == [t for t, _d in b]
    for (_t, x), (_u, y) in zip(a, b):
        np.testing.assert_allclose(y["thrust_sum"], x["thrust_sum"], rtol=1e-5)
        # the wire flight itself differs by its quantisation (~1e-7 m), the torques (up to ~6e-3
    # N m, from differentiated poses) by up to ~1e-7 N m
        np.testing.assert_allclose(y["tau"], x["tau"], rtol=1e-3, atol=1e-6)


def test_analyze_lists_and_plots_them(logs, tmp_path):
    out = tmp_path / "a"
    proc = subprocess.run([*CLI, "analyze", str(logs["inproc"]), "--out", str(out),
                           "--plot-internals", "tau", "thrust_sum"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "controller internals: thrust_sum, tau (5), t_twice" in proc.stdout
    assert (out / "internals_tau.png").stat().st_size > 0
    assert (out / "internals_thrust_sum.png").stat().st_size > 0
    report = (out / "report.md").read_text()
    assert "## Controller internals" in report and "| `tau` | 5 floats |" in report
    bad = subprocess.run([*CLI, "analyze", str(logs["inproc"]), "--out", str(out), "--quiet",
                          "--plot-internals", "nope"], capture_output=True, text=True,
                         timeout=300)
    assert bad.returncode == 2
    assert "--plot-internals nope: not in the log's internals (thrust_sum, tau, t_twice)" \
        in bad.stderr
