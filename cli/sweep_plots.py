"""Figures of a plain sweep from its summary rows: the paper's Fig. 12 (lateral acceleration
against friction) and one metric-against-key figure per swept key."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ackermann.core.params import surface_name

from .figures import (
    SWEEP_METRICS,
    key_label,
    metric_label,
    metric_words,
    pyplot,
    read_columns,
    save,
    thin,
)
from .files import as_number

FIG12_STEM = "fig12_lateral_acceleration"
FIGURE_SUFFIXES = (".png", ".svg")


def sweep_figure_stem(key: str) -> str:
    """The file stem of the figure of one swept key: ``sweep_<key>`` (``.`` and ``/`` as
    ``_``)."""
    return f"sweep_{key.replace('/', '_').replace('.', '_')}"


def sweep_figures(sweep_dir: Path, summary: dict[str, Any]) -> list[str]:
    """Fig. 12 when friction is swept (closed loop); a metric-vs-key figure for each swept key.
    A row's ``dir`` is its job's directory (summary.csv's). Returns the stems written."""
    rows = [r for r in summary["rows"] if r["status"] == "ok"]
    swept = summary["swept"]
    drawn = set()
    written = []
    if "friction" in swept and all((Path(r["dir"]) / "timeseries.csv").is_file() for r in rows):
        header = (Path(rows[0]["dir"]) / "timeseries.csv").open().readline()
        if "a_lat" in header.split(","):
            # 10 in wide: 150 dpi gives 1500 px, and draws in half the time of 200
            failed = [r for r in summary["rows"] if r["status"] != "ok" and "friction" in r]
            save(fig12(rows, swept, failed), sweep_dir / FIG12_STEM, dpi=150)
            drawn.add("friction")  # Fig. 12 has the metrics against mu already
            written.append(FIG12_STEM)
    for key in (k for k in swept if k not in drawn):
        fig = sweep_metric_figure(rows, swept, key)
        if fig is not None:
            save(fig, sweep_dir / sweep_figure_stem(key))
            written.append(sweep_figure_stem(key))
    return written


def remove_stale_figures(sweep_dir: Path, ours: list[str], written: list[str]) -> list[Path]:
    """Delete the figures (PNG and SVG) named ``ours`` that this aggregation did not write
    (``written``): a figure of an earlier aggregation or of a key no longer swept would
    show what the summary no longer says. Only these names: a user's own files stay.
    Returns the paths removed."""
    removed = []
    for stem in dict.fromkeys(ours):
        if stem in written:
            continue
        for suffix in FIGURE_SUFFIXES:
            path = sweep_dir / f"{stem}{suffix}"
            if path.is_file():
                path.unlink()
                removed.append(path)
    return removed


def _moving_until(rows: list[dict]) -> float | None:
    """[s] when the course's reference comes to rest home (run.json), plus 5 s; None if not
    recorded. After it the robot stands still: Fig. 12's time axis ends there."""
    ends = []
    for r in rows:
        try:
            info = json.loads((Path(r["dir"]) / "run.json").read_text())
            ends.append(float(info["reference"]["arrival_time"]) + 5.0)
        except (OSError, ValueError, KeyError, TypeError):
            return None
    return max(ends) if ends else None


def fig12(rows: list[dict], swept: list[str], failed: list[dict] | None = None) -> Any:
    """Lateral acceleration over time for each mu (with Table 5's names on its uneven
    ground, ``surface=table5``), and the summary panels; the μ of failed runs marked on them."""
    plt = pyplot()
    table5 = bool(rows) and all(r.get("unevenness") == "table5" for r in rows)
    mus = sorted({float(r["friction"]) for r in rows})
    others = [k for k in swept if k != "friction"]
    width, height = 10.0, 1.3 * max(len(mus), 2) + 2.0
    fig = plt.figure(figsize=(width, height))
    # A fixed layout (margins in inches): its axes and labels are the same for any sweep, and
    # it draws in half the time of constrained layout (text extents solved twice per file).
    grid = fig.add_gridspec(
        max(len(mus), 2),
        2,
        width_ratios=[1.6, 1.0],
        wspace=0.22,
        hspace=0.42,
        left=0.75 / width,
        right=1 - 0.15 / width,
        bottom=0.55 / height,
        top=1 - 0.62 / height,
    )
    # a colour per combination of the other keys; seeds are replicates in that colour (the
    # summary panels show their mean): a legend entry per series, never one per seed
    series_keys = [o for o in others if o != "seed"]
    seeds = len({r["seed"] for r in rows}) if "seed" in others else 1

    def series(r: dict) -> str:
        return " ".join(f"{o}={r[o]}" for o in series_keys)

    names = list(dict.fromkeys(series(r) for r in rows))
    color = {name: f"C{n % 10}" for n, name in enumerate(names)}
    first = None
    for i, mu in enumerate(mus):
        ax = fig.add_subplot(grid[i, 0] if len(mus) > 1 else grid[:, 0], sharex=first, sharey=first)
        first = first or ax
        labelled: set[str] = set()
        for r in (r for r in rows if float(r["friction"]) == mu):
            ts = read_columns(Path(r["dir"]) / "timeseries.csv", ("t", "a_lat"))
            k = thin(len(ts["t"]))
            name = series(r)
            label = "_nolegend_" if name in labelled or not name else name
            labelled.add(name)
            ax.plot(
                ts["t"][k],
                ts["a_lat"][k],
                lw=0.8,
                color=color[name],
                label=label,
                alpha=0.6 if seeds > 1 else 1.0,
            )
        ax.set_ylabel("$a_{lat}$ [m/s²]")
        # y given: a fixed title height (no tick labels or offsets above these axes), which
        # spares matplotlib's search for them, half of this figure's draw
        name = surface_name(mu) if table5 else "custom"
        ax.set_title(
            f"μ = {mu:g}" + (f": {name}" if name != "custom" else ""), fontsize=8, loc="left", y=1.0
        )
        if i < len(mus) - 1:
            ax.tick_params(labelbottom=False)  # one time axis, at the bottom
        if i == 0 and series_keys:  # the colours, once
            ax.legend(loc="upper right", fontsize=6, ncol=1 + (len(names) - 1) // 5)
    ax.set_xlabel("time t [s]")  # the last (lowest) of the stacked axes
    until = _moving_until(rows)
    if until is not None:  # the moving part (the panels share the time axis)
        ax.set_xlim(0.0, until)
    half = max(len(mus), 2) // 2
    ax_err = fig.add_subplot(grid[:half, 1])
    ax_lat = fig.add_subplot(grid[half:, 1], sharex=ax_err)
    mean = f" (mean of {seeds} seeds)" if seeds > 1 else ""
    for n, name in enumerate(names):
        at: dict[float, list[dict]] = {}
        for r in (r for r in rows if series(r) == name):
            at.setdefault(float(r["friction"]), []).append(r)
        mu_values = sorted(at)
        for ax_sum, panel, scale in (
            (ax_err, (("rms_error", "o-"), ("rms_error_steady", "s--")), 100.0),
            (ax_lat, (("a_lat_oscillation", "o-"), ("a_lat_rms", "s--")), 1.0),
        ):
            for metric, style in panel:
                if metric in rows[0]:
                    y = [
                        scale * float(np.mean([float(r[metric]) for r in at[m]])) for m in mu_values
                    ]
                    ax_sum.plot(
                        mu_values,
                        y,
                        style,
                        color=color[name],
                        ms=4,
                        label=f"{metric_words(metric)}{mean}" if n == 0 else "_nolegend_",
                    )
    marks = [m for m in (as_number(r.get("friction")) for r in failed or []) if m is not None]
    for n, mu in enumerate(marks):  # a failed run has no metrics: its μ is marked
        for ax_sum in (ax_err, ax_lat):
            label = "failed run" if n == 0 and ax_sum is ax_err else "_nolegend_"
            ax_sum.axvline(mu, color="#d62728", ls=":", lw=1.0, label=label)
    ax_err.tick_params(labelbottom=False)  # shares the μ axis of the panel below
    ax_err.set_ylabel("tracking error [cm]")
    for ax_sum in (ax_err, ax_lat):
        plain_decimal_axis(ax_sum)
    ax_err.legend(loc="best", fontsize=7)
    ax_err.set_title("Tracking error against μ", fontsize=9, y=1.0)
    ax_lat.set_ylabel("lateral acceleration [m/s²]")
    ax_lat.set_xlabel("friction coefficient μ" + (" (Table 5)" if table5 else " [-]"))
    ax_lat.legend(loc="best", fontsize=7)
    ax_lat.set_title("Lateral-acceleration spread against μ", fontsize=9, y=1.0)
    ground = "surfaces of different friction" if table5 else "a flat floor, friction μ swept"
    fig.suptitle(f"Fig. 12: lateral acceleration on {ground}", fontsize=10)
    return fig


def plain_decimal_axis(ax: Any) -> None:
    """The y axis of a summary panel, its tick labels plain decimals (0.2, 0.5, 1, 2), never
    powers like 9e-01: linear while its lines span less than a factor of 5, else
    logarithmic with ticks at 1, 2 and 5 of each decade (each labelled)."""
    from matplotlib.ticker import (  # noqa: PLC0415 (matplotlib: heavy)
        FuncFormatter,
        LogLocator,
        NullFormatter,
        ScalarFormatter,
    )

    # the data's lines (not the failed runs' marks, drawn across the axes)
    data = [
        np.asarray(line.get_ydata(), float)
        for line in ax.get_lines()
        if line.get_transform() == ax.transData
    ]
    values = np.concatenate(data) if data else np.array([])
    values = values[np.isfinite(values) & (values > 0)]
    if values.size == 0 or values.max() < 5 * values.min():
        formatter = ScalarFormatter(useOffset=False)
        formatter.set_scientific(False)
        ax.yaxis.set_major_formatter(formatter)
        return
    ax.set_yscale("log")
    ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.10g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())


def sweep_metric_figure(rows: list[dict], swept: list[str], key: str) -> Any:
    """Each metric against one swept key; one line per combination of the other keys. Seeds
    are replicates, not series: with ``seed`` among the other keys each line is the mean over
    the seeds with their range shaded. One legend, under the panels."""
    metrics = [m for m in SWEEP_METRICS if rows and m in rows[0]]
    if not metrics:
        return None
    plt = pyplot()
    others = [k for k in swept if k != key]
    replicates = "seed" in others
    series_keys = [k for k in others if k != "seed"]
    labels = sorted(
        {r[key] for r in rows}, key=lambda v: (as_number(v) is None, as_number(v) or 0.0, v)
    )
    numeric = all(as_number(v) is not None for v in labels)
    ncols = min(len(metrics), 4)
    nrows = -(-len(metrics) // ncols)
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(3.0 * ncols, 2.6 * nrows + 0.6), layout="constrained", squeeze=False
    )
    for ax in axes.flat[len(metrics) :]:
        ax.set_visible(False)
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(" ".join(f"{o}={r[o]}" for o in series_keys), []).append(r)
    handles: list[Any] = []
    for ax, metric in zip(axes.flat, metrics, strict=False):
        handles = []
        for n, (name, group) in enumerate(groups.items()):
            at: dict[str, list[float]] = {}
            for r in group:
                value = as_number(r.get(metric))
                if value is not None:
                    at.setdefault(r[key], []).append(value)
            keys = [v for v in labels if v in at]
            x = [float(v) if numeric else labels.index(v) for v in keys]
            mean = [float(np.mean(at[v])) for v in keys]
            color = f"C{n % 10}"
            seeds = max((len(at[v]) for v in keys), default=1)
            label = name or metric_words(metric)
            if replicates and seeds > 1:
                ax.fill_between(
                    x,
                    [min(at[v]) for v in keys],
                    [max(at[v]) for v in keys],
                    color=color,
                    alpha=0.2,
                    lw=0,
                )
                label = (
                    f"{name} (mean of {seeds} seeds, range shaded)"
                    if name
                    else (f"mean of {seeds} seeds, range shaded")
                )
            # categories are not a scale: markers only, no line joining them
            (h,) = ax.plot(
                x, mean, "o-" if numeric else "o", color=color, ms=3 if numeric else 5, label=label
            )
            handles.append(h)
        ax.set_xlabel(key_label(key))
        ax.set_ylabel(metric_label(metric), fontsize=8)
        if not numeric:
            ax.set_xticks(range(len(labels)), labels, rotation=20, fontsize=7)
    if len(handles) > 1 or replicates:
        shown = handles[:12]
        fig.legend(
            shown,
            [h.get_label() for h in shown],
            loc="outside lower center",
            ncol=min(3, len(shown)),
            fontsize=7,
            frameon=False,
        )
    fig.suptitle(f"Sweep over {key}", fontsize=10)
    return fig
