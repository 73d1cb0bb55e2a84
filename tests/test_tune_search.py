"""The search's rules without Ray: objective names checked on load, the pruner exact for a
worst-case score (a seed that diverges late prunes the trial), the sampler kept across
resumes (no point drawn again), the CMA-ES sampler, a study of another search refused,
the output folder's lock, and which code a flight is made with."""

from __future__ import annotations

from pathlib import Path

import pytest

from quadarm_sim.tomlcheck import ConfigError
from quadarm_sitl.sweeps import spec
from quadarm_sitl.sweeps.tune import (DIVERGED_SCORE, load_tune, open_study, save_sampler,
                                      score, should_prune)

TUNE = """
[tune]
name = "t"
trials = 4
seeds = [1, 2, 3]
fresh_seeds = [9]
sampler = "{sampler}"
start_from_base = false

[base]
scenario = "builtin:short_hop"

[objective]
{objective}

[params]
position_kp = {{uniform = [2.0, 4.0]}}
attitude.kp = {{uniform = [25.0, 40.0]}}
"""


def tune_file(tmp_path: Path, sampler: str = "tpe",
              objective: str = "ee_pos_err_max_m = 0.04") -> Path:
    path = tmp_path / "t.toml"
    path.write_text(TUNE.format(sampler=sampler, objective=objective))
    return path


def test_an_objective_names_a_metric_the_search_can_use(tmp_path):
    with pytest.raises(ConfigError, match=r"tune\.objective\.ee_pos_err_mx_m: not a metric an "
                                          r"objective can use \(did you mean ee_pos_err_max_m\?\)"):
        load_tune(tune_file(tmp_path, objective="ee_pos_err_mx_m = 0.04"))
    with pytest.raises(ConfigError, match=r"tune\.objective\.joint_torque_max_nm: not a metric"):
        load_tune(tune_file(tmp_path, objective="joint_torque_max_nm = 0.1"))   # a list
    with pytest.raises(ConfigError, match=r"tune\.objective\.rtf: not a metric"):
        load_tune(tune_file(tmp_path, objective="rtf = 10.0"))                  # wall clock


def test_the_median_pruner_is_refused_with_the_reason(tmp_path):
    path = tune_file(tmp_path)
    path.write_text(path.read_text().replace('start_from_base', 'pruner = "median"\nstart_from_base'))
    with pytest.raises(ConfigError, match=r"tune\.pruner: 'median' is gone.*use 'worst'"):
        load_tune(path)


def test_the_worst_pruner_stops_a_trial_whose_later_seed_diverges(tmp_path):
    """Seed 1 flies well (0.5 of scale), seed 2 diverges: the running worst jumps to 100,
    which no best complete trial can be worse than, so the trial stops there. (Optuna's
    MedianPruner judged the trial by its best step, the first seed's 0.5, and let it run.)"""
    tune = load_tune(tune_file(tmp_path))
    good = {"stable": True, "ee_pos_err_max_m": 0.02}
    late = {"stable": False, "ee_pos_err_max_m": 0.9}
    assert score([good], tune.objective) == pytest.approx(0.5)
    assert not should_prune(tune, score([good], tune.objective), best=0.8)
    assert score([good, late], tune.objective) == DIVERGED_SCORE
    assert should_prune(tune, score([good, late], tune.objective), best=0.8)
    assert not should_prune(tune, DIVERGED_SCORE, best=None)      # nothing to beat yet
    # exact: a trial equal to the best cannot become better, one below it still can
    assert should_prune(tune, 0.8, best=0.8) and not should_prune(tune, 0.79, best=0.8)


@pytest.mark.parametrize("sampler", ["tpe", "random", "cmaes"])
def test_a_resumed_study_draws_new_points(tmp_path, sampler):
    """Two trials, the study reopened as a rerun does (new objects, the same files), two
    more: none repeats a point (a sampler rebuilt from its seed would draw the first ones
    again); CMA-ES runs past its first trials."""
    import optuna
    tune = load_tune(tune_file(tmp_path, sampler))
    out = tmp_path / "out"
    out.mkdir()
    points = []

    def trials(n: int) -> None:
        study = open_study(tune, out)
        for _ in range(n):
            trial = study.ask()
            point = (trial.suggest_float("position_kp", 2.0, 4.0),
                     trial.suggest_float("attitude.kp", 25.0, 40.0))
            save_sampler(study, out)
            study.tell(trial, point[0] + point[1] / 10)
            save_sampler(study, out)
            points.append(point)

    trials(2)
    trials(3)
    assert len(set(points)) == 5, points
    study = optuna.load_study(study_name="t", storage=f"sqlite:///{out / 'study.db'}")
    assert len(study.trials) == 5


def test_a_study_of_another_search_is_refused(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    study = open_study(load_tune(tune_file(tmp_path)), out)
    study.tell(study.ask(), 1.0)
    other = load_tune(tune_file(tmp_path, objective="ee_pos_err_max_m = 0.05"))
    with pytest.raises(ConfigError, match=r"holds a study of other \[params\], \[objective\]"):
        open_study(other, out)
    open_study(load_tune(tune_file(tmp_path)), out)             # the same search: resumed


def test_the_output_folder_is_locked_while_a_sweep_writes_it(tmp_path, capsys):
    from quadarm_sitl.commands import sweeps
    out = tmp_path / "out"
    assert sweeps._out(str(out)) == out
    assert sweeps._out(str(out)) is None                        # a second writer: refused
    assert f"--out {out}: in use by pid " in capsys.readouterr().err
    lock = sweeps._held_locks.pop()
    lock.close()                                                # the first one ended
    assert sweeps._out(str(out)) == out
    sweeps._held_locks.pop().close()


def test_a_flight_id_is_made_with_the_code_that_flies_it(tmp_path, monkeypatch):
    from quadarm_sitl.code_version import code_version
    from quadarm_sitl.config import load_run_config
    from quadarm_sitl.flight.inproc import run_inproc
    sweep_file = tmp_path / "s.toml"
    sweep_file.write_text('[sweep]\nname = "s"\n[base]\nscenario = "builtin:short_hop"\n'
                          '[axes]\nseed = [1, 2]\n')
    ids = [f.id for f in spec.load_sweep(sweep_file).flights()]
    ours = code_version()
    assert len(ours["source_sha256"]) == 64 and ours["version"]
    monkeypatch.setattr(spec, "code_version",
                        lambda: {**ours, "source_sha256": "0" * 64})   # other sources
    assert not set(ids) & {f.id for f in spec.load_sweep(sweep_file).flights()}
    summary = run_inproc(load_run_config(overrides={"scenario": "builtin:short_hop"}))
    assert summary["code"] == ours                       # every summary says which code flew
