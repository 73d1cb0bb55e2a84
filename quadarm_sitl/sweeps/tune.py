"""`quadarm-sitl tune TUNE.toml --out DIR`: a search over gains with Optuna, each trial
flown as sweep flights (one per seed) on the same Ray engine, several trials at once.

The tune file (docs/sweeps.md): [tune] (the search: trials, parallel trials, sampler,
pruner, seeds, fresh seeds, the profile name to write), [base] (the run, as a sweep's:
its `gains` profile is where the search starts and what it is compared with), [params]
(the gains searched: a gain or a group of spec.GAIN_GROUPS, each `{uniform = [lo, hi]}`,
`{loguniform = [lo, hi]}` or `{randint = [a, b]}`), [objective] (metric = scale pairs).

A trial's score is the worst, over its seeds and the objective's metrics, of metric /
scale (1.0: every metric at its scale on every seed); a flight that diverges or fails
scores DIVERGED_SCORE, so that stability is a hard constraint. The pruner sees the worst
so far after each seed. The study lives in DIR/study.db (SQLite, Optuna's own storage): a
rerun resumes it (trials a killed run left running are marked failed). At the end the
best trial's gains are written as DIR/<profile>.toml (a gains file with one profile,
for `--gains-file`, `--gains`), the best and the base profiles are flown on the fresh
seeds, and DIR/report.md tells the story.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import pickle
from dataclasses import dataclass
from pathlib import Path

import tomli_w

from quadarm_sim.tomlcheck import (ConfigError, Table, did_you_mean, errors_name_source,
                                   load_toml)

from .spec import GAIN_GROUPS, Sweep, base_profile, base_run, flight_for, profile_with

DIVERGED_SCORE = 100.0
SAMPLERS = ("tpe", "random", "cmaes")
PRUNERS = ("worst", "none")
PARAM_KINDS = ("uniform", "loguniform", "randint")
# The summary's metrics an objective may name: numbers a flight gives the same on every
# run (not the wall clock), lower is better.
OBJECTIVE_METRICS = ("ee_pos_err_max_m", "ee_rot_err_max_rad", "ee_pos_err_final_m",
                     "ee_rot_err_final_rad", "ik_pos_err_max_m", "ik_rot_err_max_rad",
                     "rotor_thrust_max_n")
SAMPLER_FILE = "sampler.pkl"      # the sampler's state, kept across resumes


@dataclass(frozen=True)
class Param:
    name: str                  # a gain of the profile, or a group (attitude.kp)
    kind: str
    lo: float
    hi: float


@dataclass(frozen=True)
class Tune:
    name: str
    trials: int
    parallel: int | None       # None: as many as the cluster's CPUs fly at once
    sampler: str
    sampler_seed: int
    pruner: str
    start_from_base: bool
    seeds: tuple[int, ...]
    fresh_seeds: tuple[int, ...]
    profile: str
    objective: dict            # metric -> scale
    params: tuple[Param, ...]
    sweep: Sweep               # the base run (no axes): what every trial's flights fly

    def flights(self, gains: dict, seeds) -> list:
        return [flight_for(self.sweep, {"seed": s, **{f"gains.{k}": v
                                                      for k, v in gains.items()}})
                for s in seeds]


def load_tune(path) -> Tune:
    with errors_name_source(str(path)):
        return _tune_from_file(Path(path))


def _tune_from_file(path: Path) -> Tune:
    root = Table(load_toml(path), "tune")
    t = Table(root.raw("tune", {}), "tune")         # its keys are tune.KEY, as the file's
    name = t.string("name", path.stem)
    trials = t.integer("trials", 50, lo=1, hi=100000)
    parallel = None if t.raw("parallel", "auto") == "auto" else \
        t.integer("parallel", 2, lo=1, hi=1000)
    sampler = t.string("sampler", "tpe", choices=SAMPLERS)
    sampler_seed = t.integer("sampler_seed", 0, lo=0, hi=2**32 - 1)
    if t.raw("pruner", "worst") == "median":
        raise ConfigError("tune.pruner: 'median' is gone: Optuna's MedianPruner judged a "
                          "trial by its best seed so far, so a seed that diverged later never "
                          "pruned it; use 'worst' (a trial stops once its worst seed so far "
                          "is no better than the best complete trial) or 'none'")
    pruner = t.string("pruner", "worst", choices=PRUNERS)
    seeds = _seeds(t, "seeds", [1, 2, 3, 4, 5])
    fresh = _seeds(t, "fresh_seeds", [101, 102, 103, 104, 105])
    if set(seeds) & set(fresh):
        raise ConfigError(f"tune.fresh_seeds: {sorted(set(seeds) & set(fresh))} are "
                          "also tuning seeds: fresh seeds must be new to the search")
    profile = t.string("profile", "tuned")
    start_from_base = t.boolean("start_from_base", True)
    transport = t.string("transport", "inproc", choices=("inproc", "wire"))
    mode = t.string("mode", "lockstep", choices=("lockstep", "realtime"))
    t.done()
    base = base_run(root.table("base"), path.parent)
    o = root.table("objective")
    for k in o.keys():
        if k not in OBJECTIVE_METRICS:
            raise ConfigError(f"tune.objective.{k}: not a metric an objective can use"
                              f"{did_you_mean(k, OBJECTIVE_METRICS)}; one of "
                              f"{', '.join(OBJECTIVE_METRICS)}")
    objective = {k: o.number(k, lo=0.0, lo_open=True) for k in o.keys()}
    if not objective:
        raise ConfigError("tune.objective: name at least one summary metric and its scale, "
                          "e.g. ee_pos_err_max_m = 0.04")
    o.done()
    params = tuple(_params(root.table("params")))
    root.done()
    sweep = Sweep(name, transport, mode, False, 1, 0, base, (), str(path),
                  gains_where="tune.params.")
    tune = Tune(name, trials, parallel, sampler, sampler_seed, pruner, start_from_base, seeds,
                fresh, profile, objective, params, sweep)
    tune.flights({p.name: p.lo for p in params}, seeds[:1])     # every name is a gain
    return tune


def _seeds(t: Table, key: str, default) -> tuple[int, ...]:
    value = t.raw(key, default)
    if not isinstance(value, list) or not value or not all(
            isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 2**32 for v in value):
        raise ConfigError(f"{t.path}.{key}: must be a non-empty list of seeds (integers), "
                          f"got {value!r}")
    return tuple(value)


def _params(t: Table):
    if not t.keys():
        raise ConfigError("tune.params: name at least one gain to search, e.g. "
                          "position_kp = {uniform = [1.0, 8.0]}")
    for key, node in _leaves(t.contents()):
        if not (isinstance(node, dict) and len(node) == 1 and next(iter(node)) in PARAM_KINDS):
            raise ConfigError(f"tune.params.{key}: must be one of "
                              f"{', '.join('{' + k + ' = [lo, hi]}' for k in PARAM_KINDS)}")
        kind, spec = next(iter(node.items()))
        if not (isinstance(spec, list) and len(spec) == 2
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in spec)
                and spec[0] < spec[1] and (kind != "loguniform" or spec[0] > 0)):
            raise ConfigError(f"tune.params.{key}.{kind}: must be [lo, hi], lo < hi"
                              f"{', lo > 0' if kind == 'loguniform' else ''}; got {spec!r}")
        yield Param(key, kind, spec[0], spec[1])


def _leaves(node: dict, prefix: str = ""):
    """(dotted key, value) of every parameter in the table: nested tables are walked until
    a value that is not a table, or is one of PARAM_KINDS."""
    for key, value in node.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and not (len(value) == 1 and next(iter(value)) in PARAM_KINDS):
            yield from _leaves(value, f"{name}.")
        else:
            yield name, value


# -- the search ----------------------------------------------------------------------------
def score(summaries: list[dict], objective: dict) -> float:
    """The worst of metric / scale over the flights; DIVERGED_SCORE for an unstable one."""
    worst = 0.0
    for s in summaries:
        if not s.get("stable"):
            return DIVERGED_SCORE
        for metric, scale in objective.items():
            value = s.get(metric)
            if value is None or not math.isfinite(value):
                return DIVERGED_SCORE
            worst = max(worst, value / scale)
    return worst


def _suggest(trial, p: Param):
    if p.kind == "randint":
        return trial.suggest_int(p.name, int(p.lo), int(p.hi))
    return trial.suggest_float(p.name, p.lo, p.hi, log=p.kind == "loguniform")


def search_key(tune: Tune) -> str:
    """A hash of what makes trials comparable: the searched [params], the [objective], the
    tuning seeds and the base run. A study resumed with other ones is refused."""
    what = {"params": [dataclasses.asdict(p) for p in tune.params],
            "objective": tune.objective, "seeds": list(tune.seeds),
            "base": tune.flights({}, tune.seeds[:1])[0].files}
    return hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()[:16]


def _new_sampler(tune: Tune):
    import optuna
    return {"tpe": optuna.samplers.TPESampler, "random": optuna.samplers.RandomSampler,
            "cmaes": optuna.samplers.CmaEsSampler}[tune.sampler](seed=tune.sampler_seed)


def _sampler(tune: Tune, out: Path):
    """The sampler as the last run left it (its random state included: a resumed study
    draws new points, not the first ones again), or a new one seeded by sampler_seed."""
    path = out / SAMPLER_FILE
    if path.exists():
        sampler = pickle.loads(path.read_bytes())
        if type(sampler) is type(_new_sampler(tune)):
            return sampler
    return _new_sampler(tune)


def save_sampler(study, out: Path) -> None:
    tmp = out / f"{SAMPLER_FILE}.tmp"
    tmp.write_bytes(pickle.dumps(study.sampler))
    tmp.replace(out / SAMPLER_FILE)


def open_study(tune: Tune, out: Path):
    import optuna
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(storage=f"sqlite:///{out / 'study.db'}", study_name=tune.name,
                                direction="minimize", load_if_exists=True,
                                sampler=_sampler(tune, out),
                                pruner=optuna.pruners.NopPruner())   # ours: should_prune
    key = search_key(tune)
    stored = study.user_attrs.get("search_key")
    if stored is None and not study.trials:
        study.set_user_attr("search_key", key)
    elif stored != key:
        raise ConfigError(f"tune: {out / 'study.db'} holds a study of other [params], "
                          "[objective], seeds or [base] than this file's: its trials and "
                          "new ones would not compare; use another --out (or the file the "
                          "study was made with)")
    for t in study.get_trials(deepcopy=False,
                              states=(optuna.trial.TrialState.RUNNING,)):
        study.tell(t.number, state=optuna.trial.TrialState.FAIL)    # a killed run's
    if tune.start_from_base and not study.trials:
        study.enqueue_trial(base_values(tune))       # trial 0: the base profile itself
    return study


def best_complete(study) -> float | None:
    """The best score of the complete trials, None before the first."""
    import optuna
    values = [t.value for t in study.get_trials(deepcopy=False,
                                                states=(optuna.trial.TrialState.COMPLETE,))]
    return min(values) if values else None


def should_prune(tune: Tune, running_worst: float, best: float | None) -> bool:
    """The `worst` pruner, exact for a worst-case score: the trial's score is the worst
    over its seeds, so once the worst so far is no better than the best complete trial,
    no seed still to fly can make it the best."""
    return tune.pruner == "worst" and best is not None and running_worst >= best


def trials_at_once(tune: Tune) -> int:
    """`parallel`, or (auto) enough trials to keep the cluster's CPUs busy: its CPUs over
    a trial's (its seeds' flights), rounded up, and at least two (so that the CPUs a
    trial's last seeds leave free are used)."""
    if tune.parallel is not None:
        return tune.parallel
    import ray
    from .engine import flight_cpus
    cpus = int(ray.cluster_resources().get("CPU", 1))
    per_trial = len(tune.seeds) * flight_cpus(tune.sweep.transport)
    return max(2, -(-cpus // per_trial))


def base_values(tune: Tune) -> dict:
    """The base profile's value of each searched parameter (a group: its first gain),
    clipped into the parameter's range."""
    gains = base_profile(tune.sweep.base, Path(tune.sweep.base["folder"]))
    out = {}
    for p in tune.params:
        value = min(max(gains[GAIN_GROUPS.get(p.name, (p.name,))[0]], p.lo), p.hi)
        out[p.name] = int(value) if p.kind == "randint" else value
    return out


def search(tune: Tune, study, out: Path, progress: bool = True):
    """Run the trials the study still lacks, several at once, on Ray (already started). A
    flight Ray loses after its retries, or that fails, fails its trial (not scored; a
    rerun flies another in its place)."""
    import optuna
    from tqdm import tqdm

    from quadarm_sitl.exits import raise_if_stopped
    from .engine import ready_results, remote_fly, result_of, keep

    finished_states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    done = len(study.get_trials(deepcopy=False, states=finished_states))
    remaining = max(0, tune.trials - done)
    fly_on = remote_fly(tune.sweep.transport)
    at_once = trials_at_once(tune)
    running: dict = {}        # ref -> (trial, flight)
    per_trial: dict = {}      # trial number -> summaries so far
    with tqdm(total=tune.trials, initial=done, unit="trial", disable=not progress) as bar:
        try:
            while remaining or running:
                raise_if_stopped()          # a stop whose KeyboardInterrupt was lost
                while remaining and len(per_trial) < at_once:
                    trial = study.ask()
                    gains = {p.name: _suggest(trial, p) for p in tune.params}
                    save_sampler(study, out)
                    per_trial[trial.number] = []
                    for flight in tune.flights(gains, tune.seeds):
                        running[fly_on.remote(flight)] = (trial, flight)
                    remaining -= 1
                for ref in ready_results(list(running)):
                    trial, flight = running.pop(ref)
                    if trial.number not in per_trial:           # pruned or failed meanwhile
                        continue
                    summary, _log = result_of(ref)
                    keep(out, flight, summary, None)
                    got = per_trial[trial.number]
                    got.append(summary)
                    if summary.get("error"):
                        _end_trial(study, trial, optuna.trial.TrialState.FAIL)
                    else:
                        worst = score(got, tune.objective)
                        trial.report(worst, step=len(got))
                        if len(got) < len(tune.seeds) and not should_prune(
                                tune, worst, best_complete(study)):
                            continue
                        _finish(study, trial, got, tune)
                    del per_trial[trial.number]
                    save_sampler(study, out)
                    bar.update(1)
        finally:
            # interrupted (or failed): the trials still flying are not results. Their
            # flights are not cancelled here: Ray's cancel races the completion of a task
            # that is just finishing and can abort the driver (ray-project/ray#54260); the
            # driver's exit ends them. Their references are dropped here, while the session
            # is up: one freed after the shutdown reaches a core worker that is gone.
            running.clear()
            _fail_unfinished(study, per_trial)
    return study


def _fail_unfinished(study, numbers) -> None:
    """Interrupted: the trials still flying are not results. A signal that landed inside a
    storage call leaves the thread's session in its broken transaction ("database is
    locked"): that session is dropped (Optuna's `remove_session`, which rolls it back) and
    the trials are told again. Told or not, the next `open_study` fails what it finds
    RUNNING, as after a killed run."""
    import optuna
    for number in numbers:
        for attempt in (1, 2):
            try:
                study.tell(number, state=optuna.trial.TrialState.FAIL)
                break
            except optuna.exceptions.StorageInternalError:
                if attempt == 2:
                    return
                study._storage.remove_session()   # the study's storage: Optuna's API


def _end_trial(study, trial, state) -> None:
    """Tell the study how the trial ended. Its other flights are not cancelled (Ray's
    cancel races the completion of a task that is just finishing and can abort the
    driver, ray-project/ray#54260): they stay among the search's running flights until
    they end, their results unread, so that none still runs when the session shuts down."""
    study.tell(trial, state=state)


def _finish(study, trial, got: list[dict], tune: Tune) -> None:
    import optuna
    value = score(got, tune.objective)
    trial.set_user_attr("seeds_flown", len(got))
    trial.set_user_attr("stable", all(s.get("stable") for s in got))
    for name in ("ee_pos_err_max_m", "ee_rot_err_max_rad", "ee_pos_err_final_m",
                 "ee_rot_err_final_rad"):
        values = [s.get(name) for s in got if s.get(name) is not None]
        if values:
            trial.set_user_attr(f"worst_{name}", max(values))
    if len(got) < len(tune.seeds):
        _end_trial(study, trial, optuna.trial.TrialState.PRUNED)
    else:
        study.tell(trial, value)


def best_gains(tune: Tune, study) -> dict:
    """The base profile with the best trial's values (groups spread to their gains)."""
    base = tune.sweep.base
    return dataclasses.asdict(profile_with(base, Path(base["folder"]), study.best_params))


def write_gains_file(tune: Tune, gains: dict, out: Path) -> Path:
    path = out / f"{tune.profile}.toml"
    header = (f"# Gains found by `quadarm-sitl tune {Path(tune.sweep.source).name}`: profile "
              f"`{tune.profile}`; fly it with --gains-file {path.name} --gains {tune.profile}\n")
    path.write_text(header + tomli_w.dumps({tune.profile: gains}))
    return path


def tune_and_report(tune: Tune, out: Path, address: str | None, progress: bool):
    """The search, then the best profile written and flown with the base on the fresh
    seeds, then the report: (study, gains file, report), or None when no trial completed.
    KeyboardInterrupt passes through (the study keeps what finished)."""
    from .engine import run_flights, start_ray
    from .tune_report import write_tune_report
    study = open_study(tune, out)           # a study of another search: refused first
    stop = start_ray(address)
    try:
        study = search(tune, study, out, progress)
    finally:
        stop()
    if not any(t.value is not None for t in study.trials):
        return None
    gains = best_gains(tune, study)
    gains_path = write_gains_file(tune, gains, out)
    fresh_best = tune.flights(study.best_params, tune.fresh_seeds)
    fresh_base = tune.flights({}, tune.fresh_seeds)
    tuning_base = tune.flights({}, tune.seeds)       # the base's own score, as a trial's
    summaries = run_flights(fresh_best + fresh_base + tuning_base, out, address, progress)
    base_score = score([summaries[f.id] for f in tuning_base], tune.objective)
    report = write_tune_report(tune, study, gains, gains_path,
                               [summaries[f.id] for f in fresh_best],
                               [summaries[f.id] for f in fresh_base], out, base_score)
    return study, gains_path, report
