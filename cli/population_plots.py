"""Figures of many robots: a batch sweep's populations (distributions, scatter, heat map),
the Sobol' sensitivity of a sampled sweep, and a tune study's trials."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .figures import (
    METRIC_UNITS,
    key_label,
    metric_label,
    metric_words,
    pyplot,
    save,
)
from .files import as_number

# --- populations (``ackermann sweep --batch``) ----------------------------------------------

POPULATION_METRICS = {
    "closed_loop": ("rms_error_steady", "max_error", "min_clearance", "a_lat_oscillation"),
    "turn_test": ("turn_radius_left", "turn_radius_right", "turn_radius_asymmetry"),
    # the standard manoeuvres: each side and the asymmetry index of their headline metric
    **{
        name: tuple(f"{metric}_{side}" for side in ("left", "right", "asymmetry"))
        for name, metric in (
            ("step_steer", "response_time"),
            ("sine_with_dwell", "yaw_rate_ratio_early"),
            ("constant_radius", "understeer_gradient"),
            ("double_lane_change", "max_error"),
        )
    },
}
MAX_SERIES = 10  # groups drawn with a legend entry each; the rest together as "other groups"


def _population_groups(summary: dict[str, Any]) -> tuple[list[str], list[int]]:
    """(a label per group: its swept structural overrides, or its dead time), and each ok
    row's group index."""
    plan = summary["plan"]
    swept = set(summary["swept"])
    labels = [
        " ".join(o.lstrip("+") for o in g.structural if o.split("=", 1)[0].lstrip("+") in swept)
        or "all points"
        for g in plan.groups
    ]
    if len(set(labels)) < len(labels):  # groups split by the dead time alone
        labels = [
            f"{label} (dead-time line {g.delay_steps} samples)"
            for label, g in zip(labels, plan.groups, strict=True)
        ]
    index = [int(plan.points[int(r["job"])].group) for r in summary["rows"] if r["status"] == "ok"]
    return labels, index


def _metric_values(rows: list[dict], metric: str) -> np.ndarray:
    out = []
    for r in rows:
        v = r.get(metric, "")
        out.append(
            float(v == "True")
            if v in ("True", "False")
            else (as_number(v) if as_number(v) is not None else np.nan)
        )
    return np.asarray(out, dtype=float)


POPULATION_STEMS = ("population_distributions", "population_scatter", "population_heatmap")


def population_figures(sweep_dir: Path, summary: dict[str, Any]) -> list[str]:
    """The distributions of the main metrics per group (ECDF), each metric against each
    numeric swept key (scatter with a binned median), and a heat map when two numeric keys
    are swept on a grid. Returns the stems written (of ``POPULATION_STEMS``)."""
    rows = [r for r in summary["rows"] if r["status"] == "ok"]
    if not rows:
        return []
    scenario = summary["plan"].groups[0].scenario
    metrics = [m for m in POPULATION_METRICS.get(scenario, ()) if m in rows[0]]
    if not metrics:
        return []
    labels, group_of = _population_groups(summary)
    numeric = [
        k for k in summary["swept"] if all(as_number(r.get(k, "")) is not None for r in rows)
    ]
    distributions, scatter, heatmap = POPULATION_STEMS
    save(ecdf_figure(rows, metrics, labels, group_of), sweep_dir / distributions)
    written = [distributions]
    if numeric:
        save(scatter_figure(rows, metrics, numeric[:6], labels, group_of), sweep_dir / scatter)
        written.append(scatter)
    grid = [k for k in numeric if k != "seed"]  # seeds are replicates: averaged in a cell
    if len(grid) == 2 and not summary["plan"].options.samples and len(set(group_of)) <= 4:
        save(heatmap_figure(rows, metrics, grid, labels, group_of), sweep_dir / heatmap)
        written.append(heatmap)
    return written


def _legend_below(fig: Any, handles: list, labels: list[str]) -> None:
    """One legend for the whole figure, under its panels (never over the data), in as many
    columns as the figure's width holds (7-pt text: ~16 characters an inch)."""
    if len(labels) > 1:
        longest = max(len(label) for label in labels) + 6  # the line sample and the gap
        ncol = int(max(1, min(3, len(labels), fig.get_figwidth() * 16 // longest)))
        fig.legend(
            handles, labels, loc="outside lower center", ncol=ncol, fontsize=7, frameon=False
        )


def _series(labels: list[str], group_of: list[int]) -> list[tuple[str, np.ndarray]]:
    """(label, row mask) per drawn series: the largest groups, the rest merged."""
    group_of_arr = np.asarray(group_of)
    sizes = np.bincount(group_of_arr, minlength=len(labels))
    order = [g for g in np.argsort(-sizes, kind="stable") if sizes[g] > 0]
    series = [(labels[g], group_of_arr == g) for g in order[:MAX_SERIES]]
    rest = order[MAX_SERIES:]
    if rest:
        series.append((f"{len(rest)} other groups", np.isin(group_of_arr, rest)))
    return series


def ecdf_figure(
    rows: list[dict], metrics: list[str], labels: list[str], group_of: list[int]
) -> Any:
    """Empirical distribution of each metric over the population, one line per group."""
    plt = pyplot()
    series = _series(labels, group_of)
    fig, axes = plt.subplots(
        1,
        len(metrics),
        figsize=(2.6 * len(metrics) + 0.4, 2.9),
        layout="constrained",
        squeeze=False,
    )
    handles: list[Any] = []
    for ax, metric in zip(axes[0], metrics, strict=True):
        values = _metric_values(rows, metric)
        handles = []
        for label, mask in series:
            v = np.sort(values[mask][np.isfinite(values[mask])])
            if v.size == 0:
                continue
            # at most 2,000 steps a line: the same picture at paper size, drawn in a tenth
            k = np.unique(np.linspace(0, v.size - 1, min(v.size, 2000)).astype(int))
            (h,) = ax.step(
                v[k], (k + 1) / v.size, where="post", lw=1.2, label=f"{label} (n={v.size})"
            )
            handles.append(h)
        ax.set_xlabel(metric_label(metric), fontsize=8)
        ax.set_ylim(0, 1.02)
    axes[0][0].set_ylabel("fraction of robots ≤ value")
    _legend_below(fig, handles, [h.get_label() for h in handles])
    title = f"Population: distributions of the metrics ({len(rows)} robots)"
    fig.suptitle(title if len(metrics) > 2 else title.replace(" (", "\n("), fontsize=10)
    return fig


def _binned_median(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The median of y in quantile bins of x (the trend of a scatter): at least 25 points a
    bin, 4 to 12 bins."""
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    bins = int(np.clip(x.size // 25, 4, 12))
    if np.unique(x).size <= bins:  # a grid: the median at each value
        xs = np.unique(x)
        return xs, np.array([np.median(y[x == v]) for v in xs])
    edges = np.unique(np.quantile(x, np.linspace(0, 1, bins + 1)))
    which = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
    centres, medians = [], []
    for b in range(len(edges) - 1):
        if np.any(which == b):
            centres.append(np.median(x[which == b]))
            medians.append(np.median(y[which == b]))
    return np.asarray(centres), np.asarray(medians)


def scatter_figure(
    rows: list[dict], metrics: list[str], keys: list[str], labels: list[str], group_of: list[int]
) -> Any:
    """Each metric (rows of panels) against each swept numeric key (columns): the robots as
    dots, the binned median as a line, a colour per group."""
    plt = pyplot()
    series = _series(labels, group_of)
    fig, axes = plt.subplots(
        len(metrics),
        len(keys),
        figsize=(2.5 * len(keys) + 0.6, 1.9 * len(metrics) + 0.8),
        layout="constrained",
        squeeze=False,
        sharex="col",
        sharey="row",
    )
    alpha = float(np.clip(30.0 / max(len(rows), 1) ** 0.5, 0.05, 0.8))
    handles: list[Any] = []
    for j, key in enumerate(keys):
        x_all = _metric_values(rows, key)
        for i, metric in enumerate(metrics):
            ax = axes[i][j]
            y_all = _metric_values(rows, metric)
            handles = []
            for n, (label, mask) in enumerate(series):
                color = f"C{n % 10}"
                ax.scatter(
                    x_all[mask], y_all[mask], s=4, color=color, alpha=alpha, lw=0, rasterized=True
                )
                xs, ys = _binned_median(x_all[mask], y_all[mask])
                (h,) = ax.plot(xs, ys, "-", color=color, lw=1.4, label=label)
                handles.append(h)
            if i == len(metrics) - 1:
                ax.set_xlabel(key_label(key))
            if j == 0:
                ax.set_ylabel(metric_label(metric).replace(" [", "\n["), fontsize=8)
    _legend_below(fig, handles, [h.get_label() for h in handles])
    fig.suptitle(
        f"Population: metrics against the swept keys\n({len(rows)} robots; lines: binned medians)",
        fontsize=10,
    )
    return fig


def heatmap_figure(
    rows: list[dict], metrics: list[str], keys: list[str], labels: list[str], group_of: list[int]
) -> Any:
    """The mean of each metric over the points of each cell of a two-key grid (over the
    seeds, where seeds are swept): a row of panels per group."""
    plt = pyplot()
    a, b = (_metric_values(rows, k) for k in keys)
    xa, xb = np.unique(a), np.unique(b)
    groups = sorted(set(group_of))
    member = np.asarray(group_of)
    size = (2.9 * len(metrics) + 0.4, 2.5 * len(groups) + 0.5)
    fig, axes = plt.subplots(
        len(groups), len(metrics), figsize=size, layout="constrained", squeeze=False
    )
    for row, g in enumerate(groups):
        for ax, metric in zip(axes[row], metrics, strict=True):
            y = _metric_values(rows, metric)
            grid = np.full((xb.size, xa.size), np.nan)
            for p, va in enumerate(xa):
                for q, vb in enumerate(xb):
                    cell = y[(a == va) & (b == vb) & (member == g)]
                    if cell.size and np.isfinite(cell).any():
                        grid[q, p] = np.nanmean(cell)
            image = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(xa.size), [f"{v:g}" for v in xa], rotation=45, fontsize=7)
            ax.set_yticks(range(xb.size), [f"{v:g}" for v in xb], fontsize=7)
            ax.set_xlabel(key_label(keys[0]))
            ax.set_ylabel(key_label(keys[1]))
            ax.grid(False)
            if len(groups) > 1:
                ax.set_title(labels[g], fontsize=7)
            fig.colorbar(image, ax=ax, label=f"mean {metric_label(metric)}", shrink=0.9)
    seeds = "seeds" if any("seed" in r for r in rows) else "points"
    fig.suptitle(
        f"Population: {key_label(keys[0])} × {key_label(keys[1])} (each cell: the "
        f"mean over its {seeds})",
        fontsize=10,
    )
    return fig


def sensitivity_figure(table: dict[str, list]) -> Any:
    """Sobol indices per metric: first-order S1 and total ST of each sampled key, with their
    95 % confidence half-widths (horizontal bars: the keys' names read across)."""
    plt = pyplot()
    finite = list(
        dict.fromkeys(
            m for m, st in zip(table["metric"], table["ST"], strict=True) if np.isfinite(st)
        )
    )
    main = [m for group in POPULATION_METRICS.values() for m in group if m in finite]
    metrics = main or finite[:4]
    params = list(dict.fromkeys(table["parameter"]))
    ncols = min(4, len(metrics))
    nrows = -(-len(metrics) // ncols)
    name_width = 0.06 * max(len(p) for p in params)  # [in] the keys' names, at 7 pt
    fig, axes = plt.subplots(
        nrows,
        ncols,
        figsize=(2.3 * ncols + name_width + 0.4, (0.32 * len(params) + 0.9) * nrows + 0.8),
        layout="constrained",
        squeeze=False,
        sharey=True,
    )
    y = np.arange(len(params))
    handles: list[Any] = []
    for ax in axes.flat[len(metrics) :]:
        ax.set_visible(False)
    for ax, metric in zip(axes.flat, metrics, strict=False):
        rows = [k for k, m in enumerate(table["metric"]) if m == metric]
        h1 = ax.barh(
            y - 0.2,
            [table["S1"][k] for k in rows],
            0.4,
            xerr=[table["S1_conf"][k] for k in rows],
            capsize=2,
            label="first order S1",
        )
        h2 = ax.barh(
            y + 0.2,
            [table["ST"][k] for k in rows],
            0.4,
            xerr=[table["ST_conf"][k] for k in rows],
            capsize=2,
            label="total ST",
        )
        handles = [h1, h2]
        ax.set_yticks(y, params, fontsize=7)
        ax.invert_yaxis()  # the first sampled key on top
        ax.set_title(metric_words(metric), fontsize=9)
        ax.axvline(0, color="k", lw=0.5)
        ax.set_xlabel("Sobol index [-]")
    _legend_below(fig, handles, [h.get_label() for h in handles])
    fig.suptitle(
        "Sensitivity: share of each metric's variance due to each sampled key", fontsize=10
    )
    return fig


def tune_figure(
    trials: dict[str, Any],
    keys: list[str],
    units: dict[str, str],
    metric: str,
    statistic: str,
    minimize: bool = True,
    log: frozenset[str] = frozenset(),
) -> Any:
    """A tuning study: the objective of each finished trial with the running best (left), and
    each searched key's values against the objective (a panel per key, on a log axis for the
    keys in ``log``; the best trial ringed). ``trials``: ``number``, ``objective`` (NaN: not
    finished) and one list per key."""
    plt = pyplot()
    from matplotlib.ticker import (  # noqa: PLC0415 (matplotlib only inside figures)
        FuncFormatter,
        LogLocator,
        NullFormatter,
    )

    number = np.asarray(trials["number"], dtype=float)
    value = np.asarray(trials["objective"], dtype=float)
    done = np.isfinite(value)
    panels = 1 + len(keys)
    cols = min(panels, 3)
    rows = -(-panels // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(3.4 * cols, 2.8 * rows), squeeze=False, layout="constrained"
    )
    flat = axes.ravel()
    unit = METRIC_UNITS.get(metric, "-")
    y_label = f"{statistic} of {metric} [{unit}]"
    ax = flat[0]
    ax.plot(number[done], value[done], "o", ms=3, color="#1f77b4", label="trial")
    if done.any():
        running = (np.fmin.accumulate if minimize else np.fmax.accumulate)(value[done])
        ax.step(number[done], running, where="post", color="#d62728", label="best so far")
    ax.set_xlabel("trial [-]")
    ax.xaxis.get_major_locator().set_params(integer=True)  # trial numbers are whole
    ax.set_ylabel(y_label)
    ax.set_title("objective per trial")
    ax.legend(loc="best")
    best = int(np.nanargmin(value) if minimize else np.nanargmax(value)) if done.any() else -1
    for i, (ax, key) in enumerate(zip(flat[1:], keys, strict=False)):
        x = np.asarray(trials[key], dtype=float)
        ax.plot(x[done], value[done], "o", ms=3, color="#1f77b4", label="trial")
        if best >= 0:
            ax.plot(
                [x[best]],
                [value[best]],
                "o",
                ms=9,
                mfc="none",
                color="#d62728",
                label=f"best (trial {int(number[best])})",
            )
        if i == 0:
            ax.legend(loc="best")
        ax.set_xlabel(f"{key} [{units.get(key, '-')}]")
        if key in log:  # searched log-uniformly: the values spread evenly on a log axis
            ax.set_xscale("log")
            # plain numbers at the decades and at 2 and 5 between them (no crowded 2x10^0)
            ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
            ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_ylabel(y_label)
    finite = value[done]
    if finite.size and finite.min() > 0 and finite.max() > 20 * np.median(finite):
        for ax in flat[:panels]:  # a few bad trials would flatten the rest: log objective
            ax.set_yscale("log")
    for ax in flat[panels:]:
        ax.set_visible(False)
    return fig
