"""Sweeps and tuning on a local Ray instance: sweep files and their errors, flights that
fly alone as they flew in the sweep, resuming, Ctrl-C, failed flights as rows, and a small
Optuna search end to end. (The two-node cluster: tests/test_sweeps_cluster.py.)"""

import csv
import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from netns import in_netns

from quadarm_sim.tomlcheck import ConfigError
from quadarm_sitl.config import load_gains
from quadarm_sitl.sweeps.spec import load_sweep

# Ray's local instance in a private network namespace: nothing it opens leaves the test.
CLI = in_netns([sys.executable, "-m", "quadarm_sitl.cli"])
WALL_CLOCK_KEYS = ("wall_time_s", "rtf")        # the only keys a rerun may change

SWEEP = """
[sweep]
name = "t"
transport = "inproc"
samples = 2
sample_seed = 7

[base]
scenario = "builtin:short_hop"

[axes]
seed = {range = [1, 2]}
gains.attitude.kp = {uniform = [25.0, 35.0]}
"""


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_grid_times_draws_and_the_same_file_gives_the_same_flights(tmp_path):
    path = write(tmp_path / "s.toml", SWEEP)
    a, b = load_sweep(path).flights(), load_sweep(path).flights()
    assert len(a) == 2 * 2                                   # 2 seeds x 2 draws
    assert [f.id for f in a] == [f.id for f in b]
    kps = {f.values["gains.attitude.kp"] for f in a}
    assert len(kps) == 2 and all(25.0 <= k <= 35.0 for k in kps)
    gains = a[0].files["gains.toml"]
    kp = a[0].values["gains.attitude.kp"]
    assert f"pitch_kp = {kp}" in gains and f"roll_kp = {kp}" in gains   # the group


@pytest.mark.parametrize("change, pattern", [
    (("[sweep]", "[sweep]\ntransprt = 'wire'"), r"s\.toml: sweep: unknown field.*sweep\.transprt \(did you mean sweep\.transport\?\)"),
    (("seed = {range = [1, 2]}", "seed = {range = [2, 1]}"), r"sweep\.axes\.seed\.range: must be two integers"),
    (("seed = {range = [1, 2]}", "seed = {gauss = [0, 1]}"), r"sweep\.axes\.seed: must be a list"),
    (("gains.attitude.kp", "gains.attitude.kq"), r"sweep\.axes\.gains\.attitude\.kq: not a gain"),
    (("gains.attitude.kp = {uniform = [25.0, 35.0]}", "gains.position_kp = [-1.0]"),
     r"gains\.position_kp: -1\.0 out of range"),
    (("seed = {range = [1, 2]}", "faults.udp.los = [0.1]"), r"faults"),
    (("[base]", "[base]\nscenaro = 'x'"), r"sweep\.base\.scenaro"),
])
def test_bad_sweep_files_name_the_field(tmp_path, change, pattern):
    path = write(tmp_path / "s.toml", SWEEP.replace(*change))
    with pytest.raises(ConfigError, match=pattern):
        load_sweep(path)


def test_the_cli_stops_a_bad_sweep_with_one_line(tmp_path):
    path = write(tmp_path / "s.toml", SWEEP.replace("seed = {range", "sed = {range"))
    proc = subprocess.run([*CLI, "sweep", str(path), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "configuration error" in proc.stderr and "sweep.axes.sed" in proc.stderr


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """4 short flights swept through the CLI on a local Ray instance."""
    tmp = tmp_path_factory.mktemp("sweep")
    path = write(tmp / "s.toml", SWEEP)
    out = tmp / "out"
    proc = subprocess.run([*CLI, "sweep", str(path), "--out", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return path, out, proc


def test_the_sweep_writes_a_row_per_flight_and_each_flies_alone_the_same(swept, tmp_path):
    path, out, proc = swept
    flights = load_sweep(path).flights()
    with (out / "results.csv").open() as f:
        table = list(csv.DictReader(f))
    assert sorted(r["flight"] for r in table) == sorted(f.id for f in flights)
    assert (out / "results.parquet").read_bytes()[:4] == b"PAR1"
    assert "4 of 4 flights: 4 stable" in proc.stdout
    flight = flights[1]
    swept_summary = json.loads((out / "flights" / flight.id / "summary.json").read_text())
    alone = tmp_path / "alone.json"
    run = subprocess.run([*CLI, "run", "--config", str(out / "flights" / flight.id / "run.toml"),
                          "--transport", "inproc", "--quiet", "--no-log", "--summary", str(alone)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    alone_summary = json.loads(alone.read_text())
    for key in set(swept_summary) | set(alone_summary):
        if key not in WALL_CLOCK_KEYS:
            assert swept_summary[key] == alone_summary[key], key


def test_a_rerun_skips_the_finished_flights(swept):
    path, out, _ = swept
    stamps = {p: p.stat().st_mtime_ns for p in (out / "flights").glob("*/summary.json")}
    proc = subprocess.run([*CLI, "sweep", str(path), "--out", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    assert "4 of 4 flights" in proc.stdout
    assert "Started a local Ray instance" not in proc.stderr      # nothing to fly: no Ray


def _sweep_rows(tmp_path: Path, name: str, text: str) -> list[dict]:
    path = write(tmp_path / f"{name}.toml", text)
    proc = subprocess.run([*CLI, "sweep", str(path), "--out", str(tmp_path / name), "--quiet"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr       # a sweep never crashes
    return [json.loads((tmp_path / name / "flights" / f.id / "summary.json").read_text())
            for f in load_sweep(path).flights()]


def test_a_diverged_flight_and_a_failed_one_are_rows_not_a_crashed_sweep(tmp_path):
    """Table II diverges on the paper task (a result); a wire flight on a joint bus this
    machine does not have (socketcan) fails (an error, retried on a rerun)."""
    (diverged,) = _sweep_rows(tmp_path, "diverged", """
[base]
scenario = "builtin:paper_helix"
[axes]
gains = ["table2"]
""")
    assert diverged["stable"] is False and "error" not in diverged
    assert "EE position error" in diverged["divergence_reason"]
    (failed,) = _sweep_rows(tmp_path, "failed", """
[sweep]
transport = "wire"
[base]
scenario = "builtin:short_hop"
[base.wire]
can_interface = "socketcan"
[axes]
seed = [1]
""")
    assert failed["stable"] is False and "no summary" in failed["error"]
    assert "Address family not supported" in failed["error_detail"]
    with (tmp_path / "failed" / "results.csv").open() as f:
        (row,) = list(csv.DictReader(f))
    assert row["stable"] == "False" and row["error"]


def test_ctrl_c_keeps_the_finished_flights_and_a_rerun_flies_the_rest(tmp_path):
    path = write(tmp_path / "s.toml", SWEEP.replace("samples = 2", "samples = 4"))
    out = tmp_path / "out"
    proc = subprocess.Popen([*CLI, "sweep", str(path), "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stdout, stderr = _signal_once_a_flight_is_in(proc, out, signal.SIGINT)
    kept = list((out / "flights").glob("*/summary.json"))
    assert proc.returncode == 130, stdout + stderr        # 8 flights: not all done at once
    with (out / "results.csv").open() as f:
        assert len(list(csv.DictReader(f))) == len(kept) >= 1
    again = subprocess.run([*CLI, "sweep", str(path), "--out", str(out), "--quiet"],
                           capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "8 of 8 flights" in again.stdout


TUNE = """
[tune]
name = "t"
trials = 3
parallel = 2
seeds = [1]
fresh_seeds = [9]

[base]
scenario = "builtin:short_hop"

[objective]
ee_pos_err_max_m = 0.04

[params]
position_kp = {uniform = [2.0, 4.0]}
attitude.kp = {uniform = [25.0, 40.0]}
"""


def test_tune_writes_a_gains_file_a_study_and_a_report_and_resumes(tmp_path):
    import optuna
    path = write(tmp_path / "t.toml", TUNE)
    out = tmp_path / "out"
    proc = subprocess.run([*CLI, "tune", str(path), "--out", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    study = optuna.load_study(study_name="t", storage=f"sqlite:///{out / 'study.db'}")
    assert len(study.trials) == 3
    gains = load_gains("tuned", out / "tuned.toml")            # as --gains-file takes it
    assert gains.position_kp == pytest.approx(study.best_params["position_kp"])
    assert gains.pitch_kp == gains.roll_kp == pytest.approx(study.best_params["attitude.kp"])
    report = (out / "report.md").read_text()
    assert "Fresh seeds: 9" in report and (out / "history.png").exists()
    # the base's score on the tuning seeds, beside the best trial's
    assert re.search(r"Best: trial \d+, score [\d.]+; the base profile `default` on the same "
                     r"seeds scores [\d.]+\.", report)
    run = subprocess.run([*CLI, "run", "--transport", "inproc", "--scenario", "builtin:short_hop",
                          "--gains-file", str(out / "tuned.toml"), "--gains", "tuned",
                          "--no-log", "--quiet"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0 and "gains tuned" in run.stdout
    write(path, TUNE.replace("trials = 3", "trials = 4"))
    again = subprocess.run([*CLI, "tune", str(path), "--out", str(out), "--quiet"],
                           capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stdout + again.stderr
    study = optuna.load_study(study_name="t", storage=f"sqlite:///{out / 'study.db'}")
    assert len(study.trials) == 4                               # resumed: one more


def test_tune_fresh_seeds_must_be_new(tmp_path):
    from quadarm_sitl.sweeps.tune import load_tune
    path = write(tmp_path / "t.toml", TUNE.replace("fresh_seeds = [9]", "fresh_seeds = [1]"))
    with pytest.raises(ConfigError, match=r"fresh_seeds: \[1\] are also tuning seeds"):
        load_tune(path)


def _signal_once_a_flight_is_in(proc, out: Path, sig) -> tuple[str, str]:
    try:
        deadline = time.monotonic() + 300
        while not list((out / "flights").glob("*/summary.json")):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.2)
        proc.send_signal(sig)
        return proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_sigterm_ends_a_sweep_as_ctrl_c_does_after_ray_started(tmp_path):
    """A batch scheduler's SIGTERM reaches the sweep after ray.init (which installs a
    handler of its own): the table and the report are written, exit status 130."""
    path = write(tmp_path / "s.toml", SWEEP.replace("samples = 2", "samples = 4"))
    out = tmp_path / "out"
    proc = subprocess.Popen([*CLI, "sweep", str(path), "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stdout, stderr = _signal_once_a_flight_is_in(proc, out, signal.SIGTERM)
    assert proc.returncode == 130, stdout + stderr        # 8 flights: not all done at once
    kept = list((out / "flights").glob("*/summary.json"))
    with (out / "results.csv").open() as f:
        assert len(list(csv.DictReader(f))) == len(kept) >= 1
    assert (out / "report.md").exists() and "interrupted: rerun" in stderr


def test_sigterm_ends_a_tune_and_keeps_the_study(tmp_path):
    import optuna
    path = write(tmp_path / "t.toml", TUNE.replace("trials = 3", "trials = 20")
                 .replace("seeds = [1]", "seeds = [1, 2]"))
    out = tmp_path / "out"
    proc = subprocess.Popen([*CLI, "tune", str(path), "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stdout, stderr = _signal_once_a_flight_is_in(proc, out, signal.SIGTERM)
    assert proc.returncode == 130, stdout + stderr
    assert "interrupted: the study is kept in study.db" in stderr
    study = optuna.load_study(study_name="t", storage=f"sqlite:///{out / 'study.db'}")
    states = {t.state for t in study.trials}
    assert optuna.trial.TrialState.RUNNING not in states        # told, each one


PROBE = """
import sys
import ray
from quadarm_sitl.sweeps import engine
ray.init(address="local", include_dashboard=False, _node_ip_address="127.0.0.1",
         log_to_driver=False, runtime_env={"env_vars": {"PYTHONPATH": sys.argv[1]}})
try:
    engine.check_nodes_code()
    print("the same code")
except engine.CodeMismatch as exc:
    print(exc)
finally:
    ray.shutdown()
"""


def test_a_node_with_other_code_is_refused_naming_it(tmp_path):
    """The node's workers import another checkout (one comment added to one module): the
    probe names the node, its version and its sources' hash beside the driver's."""
    import importlib.util
    import shutil
    from quadarm_sitl.code_version import PACKAGES, code_version
    other = tmp_path / "other_checkout"
    for name in PACKAGES:
        src = Path(next(iter(importlib.util.find_spec(name).submodule_search_locations)))
        shutil.copytree(src, other / name, ignore=shutil.ignore_patterns("__pycache__"))
    module = other / "quadarm_sitl" / "code_version.py"
    module.write_text(module.read_text() + "\n# another checkout\n")
    script = write(tmp_path / "probe.py", PROBE)
    proc = subprocess.run(in_netns([sys.executable, "-P", str(script), str(other)]),
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    ours = code_version()["source_sha256"][:12]
    assert re.search(rf"these nodes run other code than this driver \(version \S+, sources "
                     rf"{ours}\): 127\.0\.0\.1 \(node [0-9a-f]{{8}}\): version \S+, sources "
                     rf"(?!{ours})[0-9a-f]{{12}}", proc.stdout), proc.stdout + proc.stderr
