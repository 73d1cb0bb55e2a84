"""DIR/report.md of a tune: the optimisation history, the parameters' importances, the
best profile against the base one, both flown on seeds the search never saw."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt          # noqa: E402

from quadarm_sitl.flight.metrics import FINAL_WINDOW_S   # noqa: E402

METRICS = (("ee_pos_err_max_m", "EE position error max", 1e3, "mm"),
           ("ee_rot_err_max_rad", "EE orientation error max", 1e3, "mrad"),
           ("ee_pos_err_final_m", f"EE position error, last {FINAL_WINDOW_S:g} s mean", 1e3, "mm"),
           ("ee_rot_err_final_rad", f"EE orientation error, last {FINAL_WINDOW_S:g} s mean", 1e3, "mrad"),
           ("rotor_thrust_min_n", "rotor thrust min", 1.0, "N"),
           ("rotor_thrust_max_n", "rotor thrust max", 1.0, "N"))


def history_figure(study, out: Path) -> Path:
    trials = [t for t in study.trials if t.value is not None]
    fig, ax = plt.subplots(figsize=(8, 4))
    x = [t.number for t in trials]
    y = [t.value for t in trials]
    best = [min(y[:i + 1]) for i in range(len(y))]
    ax.plot(x, y, "o", ms=3, alpha=0.6, label="trial score")
    ax.step(x, best, where="post", color="C3", label="best so far")
    ax.set_yscale("log")
    ax.set_xlabel("trial")
    ax.set_ylabel("score (worst metric / scale over the seeds)")
    ax.set_title(f"{study.study_name}: optimisation history (pruned and diverged trials: "
                 "score 100 or not shown)")
    ax.grid(alpha=0.3)
    ax.legend()
    path = out / "history.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def importances(study) -> dict[str, float]:
    import optuna
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    if len(complete) < 3 or len(study.best_params) < 2:
        return {}
    return optuna.importance.get_param_importances(study)


def _cell(summaries: list[dict], key: str, scale: float) -> str:
    values = [s.get(key) for s in summaries]
    if not values or any(v is None or not math.isfinite(v) for v in values):
        return "n/a"
    pick = min if key == "rotor_thrust_min_n" else max
    return f"{pick(values) * scale:.1f}"


def write_tune_report(tune, study, gains: dict, gains_path: Path, fresh_best: list[dict],
                      fresh_base: list[dict], out: Path, base_score: float | None = None
                      ) -> Path:
    """The report; `base_score`: the base profile's score on the tuning seeds (the same
    score a trial gets), for the best trial's to be read against."""
    import optuna
    states = [t.state for t in study.trials]
    count = {s.name.lower(): states.count(s) for s in optuna.trial.TrialState}
    history = history_figure(study, out)
    imp = importances(study)
    base_name = tune.sweep.base["gains"]
    lines = [
        f"# Tune `{tune.name}`",
        "",
        f"Source: `{tune.sweep.source}`. {len(study.trials)} trials ({count.get('complete', 0)} "
        f"complete, {count.get('pruned', 0)} pruned, {count.get('fail', 0)} failed), "
        f"sampler {tune.sampler} (seed {tune.sampler_seed}), pruner {tune.pruner}; each trial "
        f"flies seeds {', '.join(map(str, tune.seeds))} ({tune.sweep.transport}).",
        "",
        "Score of a trial: the worst over its seeds of "
        + ", ".join(f"{k} / {v:g}" for k, v in tune.objective.items())
        + f"; a diverged flight scores 100. Best: trial {study.best_trial.number}, score "
        f"{study.best_value:.4f}"
        + (f"; the base profile `{tune.sweep.base['gains']}` on the same seeds scores "
           f"{base_score:.4f}" if base_score is not None else "") + ".",
        "",
        f"![optimisation history]({history.name})",
        "",
        "## The best profile",
        "",
        f"Written as `{gains_path.name}` (profile `{tune.profile}`): fly it with "
        f"`quadarm-sitl run --gains-file {gains_path} --gains {tune.profile}`.",
        "",
        "| parameter | searched | best |",
        "| --- | --- | --- |",
    ]
    for p in tune.params:
        lines.append(f"| `{p.name}` | {p.kind} [{p.lo:g}, {p.hi:g}] | "
                     f"{study.best_params.get(p.name, float('nan')):.4g} |")
    if imp:
        lines += ["", "Parameter importances (Optuna's `get_param_importances`, over the "
                  "complete trials):", "", "| parameter | importance |", "| --- | --- |"]
        lines += [f"| `{k}` | {v:.3f} |" for k, v in imp.items()]
    stable_best = sum(bool(s.get("stable")) for s in fresh_best)
    stable_base = sum(bool(s.get("stable")) for s in fresh_base)
    lines += [
        "",
        f"## Fresh seeds: {', '.join(map(str, tune.fresh_seeds))}",
        "",
        "Flown after the search, on seeds it never saw: the worst over the seeds (for the "
        "rotor thrust, the extreme).",
        "",
        f"| metric | `{tune.profile}` | `{base_name}` (the base) |",
        "| --- | --- | --- |",
        f"| stable | {stable_best} / {len(fresh_best)} | {stable_base} / {len(fresh_base)} |",
    ]
    for key, label, scale, unit in METRICS:
        lines.append(f"| {label} [{unit}] | {_cell(fresh_best, key, scale)} | "
                     f"{_cell(fresh_base, key, scale)} |")
    better = all(
        _better(fresh_best, fresh_base, key) for key, *_ in METRICS[:4]) and \
        stable_best == len(fresh_best)
    lines += ["", ("The tuned profile beats the base on every error metric on the fresh "
                   "seeds." if better else
                   "The tuned profile does not beat the base on every error metric on the "
                   "fresh seeds."), ""]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _better(a: list[dict], b: list[dict], key: str) -> bool:
    va = [s.get(key) for s in a]
    vb = [s.get(key) for s in b]
    if any(v is None for v in va):
        return False
    if any(v is None for v in vb):
        return True
    return max(va) < max(vb)
