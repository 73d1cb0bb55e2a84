"""The sweep's report: DIR/report.md and its figures (PNG) beside it, from the table alone.

`write_report(sweep, table, out, n_flights)` writes a header (the sweep, how many flights are in the
table, how many stable, diverged (reasons counted), failed (errors counted)), the error
metrics over the stable flights (min, median, p90, max, and the worst flight's id, to
re-fly with `quadarm-sitl run --config DIR/flights/<id>/run.toml`), and the figures: the
error distributions, each peak error against each swept axis (labelled by
quadarm_sitl.sweeps.labels), and the stability region over the first two swept axes (or
why there is none). Rows may lack metrics (a failed flight) or hold None/NaN; an empty
table (Ctrl-C before any flight) gives a report saying so. A figure that fails is skipped
with a warning and named in the report, so that a report after hours of flights is never
lost to a plot. `outcome_line` is the command's last line, from the header's counts.

About 470 lines: three Markdown sections and three figures, one function each, over a
few helpers that read a row (status, value) and lay out a swept axis (_positions, _scale).
"""

from __future__ import annotations

import json
import math
import re
import warnings
from collections import Counter
from pathlib import Path
from urllib.parse import quote

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from .labels import axis_label  # noqa: E402
from .spec import Sweep  # noqa: E402

DPI = 110
# (key, label, unit, scale from the summary's unit, worst is "max" or "min")
ERRORS = (
    ("ee_pos_err_max_m", "EE position error, peak", "mm", 1e3, "max"),
    ("ee_rot_err_max_rad", "EE orientation error, peak", "mrad", 1e3, "max"),
    ("ee_pos_err_final_m", "EE position error, final", "mm", 1e3, "max"),
    ("ee_rot_err_final_rad", "EE orientation error, final", "mrad", 1e3, "max"),
)
THRUST = (
    ("rotor_thrust_min_n", "rotor thrust, lowest", "N", 1.0, "min"),
    ("rotor_thrust_max_n", "rotor thrust, highest", "N", 1.0, "max"),
    ("rotor_saturated_s", "rotor saturation (4 rotors summed)", "s", 1.0, "max"),
)
PEAKS = ERRORS[:2]
STABLE_C, DIVERGED_C, FAILED_C = "tab:blue", "tab:red", "tab:gray"


# -- reading the rows ---------------------------------------------------------------------
def _truthy(v) -> bool:
    return v is True or (isinstance(v, str) and v.strip().lower() in ("true", "1"))


def status(row: dict) -> str:
    """"failed" (no metrics), "stable" or "diverged"."""
    if row.get("error"):
        return "failed"
    return "stable" if _truthy(row.get("stable")) else "diverged"


def settled(row: dict) -> bool:
    """A stable flight's `settled` (True for a row of before the key)."""
    return "settled" not in row or _truthy(row["settled"])


def value(row: dict, key: str, scale: float = 1.0) -> float:
    """The row's number at `key` (scaled), NaN when missing or not a finite number; a list
    (rotor_saturated_s, also as JSON text) is summed."""
    v = row.get(key)
    if isinstance(v, str):
        try:
            v = json.loads(v)
        except ValueError:
            return math.nan
    if isinstance(v, (list, tuple)):
        v = sum(float(x) for x in v if isinstance(x, (int, float))) if v else None
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        return math.nan
    v = float(v) * scale
    return v if math.isfinite(v) else math.nan


def _reason(text) -> str:
    """A divergence reason without its measured value, so that alike ones group:
    "EE position error 0.134 m > 0.1 m" -> "EE position error > 0.1 m"."""
    return re.sub(r"\s[-+]?\d[\d.]*(e[-+]?\d+)?( [a-z/]+)? > ", " > ", str(text or "unknown"))


def _swept(sweep: Sweep, table: list[dict]) -> list[tuple[str, list]]:
    """(axis key, its distinct values in the table, in flight order) for every axis of
    the sweep with more than one value in the table."""
    out = []
    for axis in sweep.axes:
        seen = list(dict.fromkeys(_hashable(r.get(axis.key)) for r in table))
        if len(seen) > 1:
            out.append((axis.key, seen))
    return out


def _hashable(v):
    return json.dumps(v) if isinstance(v, (list, dict)) else v


def _numeric(values: list) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _positions(table: list[dict], key: str, values: list):
    """x positions of the rows on an axis: the values (numeric axis) or the category's
    index; returns (x, tick positions, tick labels) (no ticks for a numeric axis)."""
    if _numeric(values):
        return np.array([value(r, key) for r in table]), None, None
    index = {v: i for i, v in enumerate(values)}
    x = np.array([index[_hashable(r.get(key))] for r in table], dtype=float)
    return x, list(range(len(values))), [str(v) for v in values]


# -- formatting ---------------------------------------------------------------------------
def _fmt(v: float) -> str:
    if v is None or not math.isfinite(v):
        return "n/a"
    return f"{v:.0f}" if abs(v) >= 1000 else f"{v:.3g}"


def _ids(rows: list[dict], n: int = 3) -> str:
    ids = [f"`{r.get('flight')}`" for r in rows[:n]]
    return ", ".join(ids) + (f", ... ({len(rows)})" if len(rows) > n else "")


def outcomes(table: list[dict]) -> dict[str, list[dict]]:
    """The rows by outcome: "stable" (of them "settled" and "not settled"), "diverged",
    "failed"."""
    groups = {s: [r for r in table if status(r) == s] for s in ("stable", "diverged", "failed")}
    groups["settled"] = [r for r in groups["stable"] if settled(r)]
    groups["not settled"] = [r for r in groups["stable"] if not settled(r)]
    return groups


def outcome_line(table: list[dict], n_flights: int) -> str:
    """The sweep's one line of outcomes, as `quadarm-sitl sweep` prints it at the end."""
    n = {k: len(rows) for k, rows in outcomes(table).items()}
    return (f"{len(table)} of {n_flights} flights: {n['stable']} stable ({n['settled']} "
            f"settled, {n['not settled']} not settled), {n['diverged']} diverged, "
            f"{n['failed']} failed")


# -- the Markdown sections ----------------------------------------------------------------
def header(sweep: Sweep, table: list[dict], n_flights: int) -> list[str]:
    groups = outcomes(table)
    how = sweep.transport + (f", {sweep.mode}" if sweep.transport == "wire" else "")
    axes = ", ".join(f"`{a.key}` ({a.kind})" for a in sweep.axes) or "none"
    lines = [f"# Sweep report: {sweep.name}", "",
             f"- sweep file: `{sweep.source}`",
             f"- transport: {how}",
             f"- axes: {axes}",
             f"- flights in the table: {len(table)} of {n_flights}",
             f"- stable: {len(groups['stable'])}",
             f"- of the stable, settled: {len(groups['settled'])}, not "
             f"settled: {len(groups['not settled'])}",
             f"- diverged: {len(groups['diverged'])}",
             f"- failed: {len(groups['failed'])}",
             "- the table: [results.csv](results.csv), [results.parquet](results.parquet)",
             ""]
    if not table:
        lines += ["No flights in the table: the sweep was stopped before any flight "
                  "finished. Rerun the same command to fly them.", ""]
    for title, rows, key in (("Divergence reasons", groups["diverged"], "divergence_reason"),
                             ("Failed flights (rerun the sweep to retry them)",
                              groups["failed"], "error")):
        if not rows:
            continue
        by = Counter(_reason(r.get(key)) if key == "divergence_reason" else str(r.get(key))
                     for r in rows)
        lines += [f"## {title}", ""]
        for text, n in by.most_common():
            of = [r for r in rows if (_reason(r.get(key)) if key == "divergence_reason"
                                      else str(r.get(key))) == text]
            lines.append(f"- {n} x {text} (e.g. {_ids(of)})")
        lines.append("")
    lines += where_it_fails(sweep, table)
    return lines


def where_it_fails(sweep: Sweep, table: list[dict]) -> list[str]:
    """Every flight that diverged, failed or did not settle, with its swept values: where
    in the sweep it went wrong, when, and why."""
    rows = []
    for r in table:
        st = status(r)
        if st == "stable" and settled(r):
            continue
        if st == "diverged":
            outcome, at, why = "diverged", _fmt(value(r, "diverged_at_s")), \
                str(r.get("divergence_reason"))
        elif st == "failed":
            outcome, at, why = "failed", "n/a", str(r.get("error"))
        else:
            outcome, at = "not settled", "n/a"
            why = (f"final EE error {value(r, 'ee_pos_err_final_m', 1e3):.1f} mm, "
                   f"{value(r, 'ee_rot_err_final_rad', 1e3):.1f} mrad")
        swept = ", ".join(f"`{a.key}` = {_hashable(r.get(a.key))}" for a in sweep.axes)
        rows.append(f"| `{r.get('flight')}` | {swept or 'n/a'} | {outcome} | {at} | {why} |")
    if not rows:
        return []
    return (["## Where it fails", "",
             "| flight | swept values | outcome | at (s) | reason |",
             "| --- | --- | --- | --- | --- |"] + rows + [""])


def metrics_table(table: list[dict], out: Path) -> list[str]:
    stable = [r for r in table if status(r) == "stable"]
    lines = ["## Errors over the stable flights", ""]
    if not stable:
        return lines + ["No stable flights: no metrics.", ""]
    lines += [f"Over {len(stable)} stable flights. The worst flight is the one with the "
              "largest value (the lowest for the lowest thrust); re-fly one with "
              f"`quadarm-sitl run --config {out}/flights/<id>/run.toml`.", "",
              "| metric | unit | min | median | p90 | max | worst flight |",
              "|---|---|---|---|---|---|---|"]
    for key, label, unit, scale, worst in ERRORS + THRUST:
        v = np.array([value(r, key, scale) for r in stable])
        ok = np.isfinite(v)
        if not ok.any():
            continue
        i = int(np.nanargmax(v) if worst == "max" else np.nanargmin(v))
        q = np.percentile(v[ok], [0, 50, 90, 100])
        who = f"`{stable[i].get('flight')}`" if q[0] < q[-1] or ok.sum() == 1 else "all equal"
        lines.append(f"| {label} | {unit} | " + " | ".join(_fmt(x) for x in q) + f" | {who} |")
    return lines + [""]


# -- the figures ----------------------------------------------------------------------------
def _finish(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _no_data(ax) -> None:
    ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes,
            color="gray")


def fig_distributions(sweep: Sweep, table: list[dict], out: Path) -> Path:
    """The four error metrics' histograms: stable flights, diverged ones stacked on top."""
    fig, axes = plt.subplots(2, 2, figsize=(9.0, 6.5))
    for ax, (key, label, unit, scale, _w) in zip(axes.flat, ERRORS):
        sets = [np.array([value(r, key, scale) for r in table if status(r) == s])
                for s in ("stable", "diverged")]
        sets = [a[np.isfinite(a)] for a in sets]
        both = np.concatenate(sets)
        if not both.size:
            _no_data(ax)
        else:
            edges = np.histogram_bin_edges(both, bins="auto")
            if len(edges) > 41:
                edges = np.histogram_bin_edges(both, bins=40)
            ax.hist(sets, bins=edges, stacked=True, color=[STABLE_C, DIVERGED_C],
                    label=[f"stable ({sets[0].size})", f"diverged ({sets[1].size})"])
            ax.legend(fontsize=8)
        ax.set_xlabel(f"{label} [{unit}]")
        ax.set_ylabel("flights")
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{sweep.name}: error distributions over {len(table)} flights", fontsize=10)
    return _finish(fig, out / "sweep_error_hist.png")


def _mark_top(ax, x, label: str, color: str, marker: str, y: float) -> None:
    """Points without a usable error, at a fixed height near the top of the panel."""
    if len(x):
        ax.scatter(x, np.full(len(x), y), transform=ax.get_xaxis_transform(), color=color,
                   marker=marker, s=40, label=label, clip_on=False)


def fig_axis(sweep: Sweep, table: list[dict], key: str, values: list, out: Path) -> Path:
    """The peak EE errors against one swept axis; diverged flights as red x at the top."""
    x, ticks, labels = _positions(table, key, values)
    if ticks is not None:          # categories: spread the flights a little to see them all
        x = x + np.random.default_rng(0).uniform(-0.15, 0.15, len(x))
    st = np.array([status(r) for r in table])
    fig, axes = plt.subplots(1, 2, figsize=(10.0, 4.2))
    for ax, (mkey, label, unit, scale, _w) in zip(axes, PEAKS):
        y = np.array([value(r, mkey, scale) for r in table])
        ok = (st == "stable") & np.isfinite(y)
        ax.scatter(x[ok], y[ok], color=STABLE_C, s=22, alpha=0.75,
                   label=f"stable ({int(ok.sum())})")
        if not ok.any():
            _no_data(ax)
        else:                      # headroom: the marks at the top are no values
            lo, hi = ax.get_ylim()
            ax.set_ylim(lo, lo + (hi - lo) / 0.85)
        _mark_top(ax, x[st == "diverged"], f"diverged ({int((st == 'diverged').sum())}), at the top",
                  DIVERGED_C, "x", 0.96)
        _mark_top(ax, x[st == "failed"], f"failed ({int((st == 'failed').sum())})",
                  FAILED_C, "v", 0.90)
        _scale(ax, "x", x, ticks, labels)
        ax.set_xlabel(axis_label(key))
        ax.set_ylabel(f"{label} [{unit}]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="center right")
    fig.suptitle(f"{sweep.name}: peak EE errors against {key}", fontsize=10)
    return _finish(fig, out / f"sweep_axis_{_slug(key)}.png")


def fig_stability(sweep: Sweep, table: list[dict], a: tuple, b: tuple, out: Path) -> Path:
    """Stable vs diverged over two swept axes; the stable ones coloured by their peak EE
    position error. Flights at the same point (other axes pooled) are drawn as one: its
    worst stable error, a red x if any diverged, "k/n" diverged beside it."""
    (ka, va), (kb, vb) = a, b
    xa, ta, la = _positions(table, ka, va)
    xb, tb, lb = _positions(table, kb, vb)
    cells: dict[tuple, list[dict]] = {}
    for xi, yi, row in zip(xa, xb, table):
        cells.setdefault((float(xi), float(yi)), []).append(row)
    fig, ax = plt.subplots(figsize=(7.5, 5.8))
    pts, err, bad = [], [], []
    for (xi, yi), rows in cells.items():
        e = [value(r, "ee_pos_err_max_m", 1e3) for r in rows if status(r) == "stable"]
        e = [v for v in e if math.isfinite(v)]
        if e:
            pts.append((xi, yi))
            err.append(max(e))
        n_bad = sum(status(r) != "stable" for r in rows)
        if n_bad:
            bad.append((xi, yi))
            if len(rows) > 1:
                ax.annotate(f"{n_bad}/{len(rows)}", (xi, yi), textcoords="offset points",
                            xytext=(7, 5), fontsize=7, color=DIVERGED_C)
    if pts:
        p = np.array(pts)
        sc = ax.scatter(p[:, 0], p[:, 1], c=err, cmap="viridis", s=90, edgecolors="k",
                        linewidths=0.5, label="stable (colour: worst peak EE pos. error)")
        fig.colorbar(sc, ax=ax, label="EE position error, peak [mm]")
    if bad:
        q = np.array(bad)
        ax.scatter(q[:, 0], q[:, 1], color=DIVERGED_C, marker="x", s=90, linewidths=2,
                   label="diverged or failed (k/n: of n flights there)")
    _scale(ax, "x", xa, ta, la)
    _scale(ax, "y", xb, tb, lb)
    others = [k for k, _v in _swept(sweep, table) if k not in (ka, kb)]
    ax.set_xlabel(axis_label(ka))
    ax.set_ylabel(axis_label(kb))
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(f"{sweep.name}: stability region over {ka} and {kb}"
                 + (f"\n(pooled over {', '.join(others)})" if others else ""), fontsize=10)
    return _finish(fig, out / "sweep_stability.png")


def _scale(ax, which: str, pos, ticks, labels) -> None:
    """One axis of a panel over a swept axis: the categories' ticks, or a linear (log, for
    positive values over 50x or more) scale; limits over every flight's position, so the
    marks at the top (placed in axes coordinates) are never out of view."""
    lim = ax.set_xlim if which == "x" else ax.set_ylim
    if ticks is not None:
        (ax.set_xticks if which == "x" else ax.set_yticks)(
            ticks, labels, rotation=20 if which == "x" and len(labels) > 4 else 0)
        lim(-0.5, len(ticks) - 0.5)
        return
    pos = np.asarray(pos, dtype=float)
    pos = pos[np.isfinite(pos)]
    if not pos.size:
        return
    lo, hi = float(pos.min()), float(pos.max())
    if lo > 0 and hi / lo >= 50:
        (ax.set_xscale if which == "x" else ax.set_yscale)("log")
        lim(lo / 1.3, hi * 1.3)
        return
    pad = 0.06 * (hi - lo) if hi > lo else max(abs(lo) * 0.1, 0.5)
    lim(lo - pad, hi + pad)
    if np.all(pos == np.round(pos)):           # integers (seeds): integer ticks
        (ax.xaxis if which == "x" else ax.yaxis).set_major_locator(MaxNLocator(integer=True))


def _slug(key: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", key)


def stability_axes(sweep: Sweep, swept: list[tuple[str, list]]) -> tuple | None:
    """The two axes of the stability figure: the sweep file's `stability_axes`, else the
    first two swept ones other than `seed` (the seeds are pooled); None with fewer."""
    if sweep.stability_axes:
        by_key = dict(swept)
        pair = [(k, by_key[k]) for k in sweep.stability_axes if k in by_key]
    else:
        pair = [(k, v) for k, v in swept if k != "seed"][:2]
    return tuple(pair) if len(pair) == 2 else None


def no_stability_figure(sweep: Sweep, swept: list[tuple[str, list]]) -> str:
    """Why there is no stability figure, when `stability_axes` found no pair."""
    varied = [k for k, _v in swept]
    if sweep.stability_axes:
        named = " and ".join(f"`{k}`" for k in sweep.stability_axes)
        flat = [f"`{k}`" for k in sweep.stability_axes if k not in varied]
        return (f"the sweep file's `stability_axes` names {named}, and {' and '.join(flat)} "
                f"{'has' if len(flat) == 1 else 'have'} one value in the table")
    others = [f"`{k}`" for k in varied if k != "seed"]
    return ("it needs two swept axes besides `seed` (the seeds are pooled), and the table "
            + (f"has one: {others[0]}" if others else "has none")
            + " (`stability_axes` in the sweep file can name `seed` as one)")


def figures(sweep: Sweep, table: list[dict], out: Path) -> tuple[list, list[str]]:
    """Draw the figures: (path, caption, how to read it) of each one drawn, and a line for
    each figure not drawn, saying why."""
    swept = _swept(sweep, table)
    todo = [(fig_distributions, (), "Error distributions",
             "Each panel counts the flights by one error metric; stable flights in blue, "
             "diverged ones stacked in red (their error is the one at divergence). A long "
             "tail to the right is a few flights that flew much worse than the rest.")]
    for key, values in swept:
        todo.append((fig_axis, (key, values), f"Peak EE errors against `{key}`",
                     f"Each dot is a stable flight at its `{key}` value; red x at the top "
                     "are the diverged flights (grey triangles: failed). A trend shows how "
                     f"`{key}` drives the error; red marks show where it stops flying."))
    pair = stability_axes(sweep, swept)
    if pair:
        todo.append((fig_stability, pair,
                     f"Stability region over `{pair[0][0]}` and `{pair[1][0]}`",
                     "Each point is one combination of the two axes, the flights of the "
                     "other axes there pooled (the seeds, unless named): a coloured dot if a "
                     "flight there was stable (the colour is its worst peak EE position "
                     "error, yellow is worse), a red x if any diverged (k/n: how many of "
                     "the flights there). The stable region is where the dots are."))
    drawn, not_drawn = [], []
    if not pair:
        not_drawn.append(f"No stability region: {no_stability_figure(sweep, swept)}.")
    for fn, extra, caption, how in todo:
        try:
            drawn.append((fn(sweep, table, *extra, out), caption, how))
        except Exception as exc:          # one bad figure must not cost the report
            plt.close("all")
            why = f"{type(exc).__name__}: {exc}"
            warnings.warn(f"{fn.__name__}: not drawn ({why})", stacklevel=2)
            not_drawn.append(f"Not drawn: {caption} ({why}).")
    return drawn, not_drawn


def write_report(sweep: Sweep, table: list[dict], out: Path, n_flights: int) -> Path:
    """Write out/report.md and its figures beside it (`n_flights`: the sweep's, as flown:
    its files may be gone since); return the report's path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lines = header(sweep, table, n_flights)
    if table:
        lines += metrics_table(table, out)
        drawn, not_drawn = figures(sweep, table, out)
        lines += ["## Figures", ""]
        for path, caption, how in drawn:
            lines += [f"### {caption}", "", f"![{caption.replace('`', '')}]({quote(path.name)})", "",
                      f"How to read: {how}", ""]
        for why in not_drawn:
            lines += [why, ""]
        one = [a.key for a in sweep.axes if a.key not in dict(_swept(sweep, table))]
        if one:
            lines += [f"Axes with one value in the table (no figure): "
                      f"{', '.join(f'`{k}`' for k in one)}.", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines).rstrip() + "\n")
    return path
