"""Figures a reader can read: plain tick labels, words and units instead of column names,
titles that say what the run's ground is, and a sweep's figures that match its summary."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from ackermann.cli import figures, population_plots, sweep_plots

PLAIN_DECIMAL = re.compile(r"^\d+(\.\d+)?$")  # 0.2, 1, 50: no 9e-01, no 10^x
COLUMN = re.compile(r"[a-z0-9]+_[a-z0-9_]+")  # a CSV column's name: rms_error_steady


def _fig12_rows(tmp_path: Path, errors: list[float], unevenness: str) -> list[dict]:
    """Rows of a friction sweep as the summary gives them, each with a tiny timeseries."""
    rows = []
    mus = [0.2, 0.4, 0.6, 0.8, 0.9][: len(errors)]
    for k, (mu, e) in enumerate(zip(mus, errors, strict=True)):
        d = tmp_path / str(k)
        d.mkdir()
        t = np.linspace(0.0, 2.0, 21)
        a_lat = 0.3 * np.sin(t) * mu
        rows_text = "\n".join(f"{a:g},{b:g}" for a, b in zip(t, a_lat, strict=True))
        (d / "timeseries.csv").write_text("t,a_lat\n" + rows_text + "\n")
        rows.append(
            {
                "job": str(k),
                "friction": str(mu),
                "status": "ok",
                "dir": str(d),
                "rms_error": str(e),
                "rms_error_steady": str(0.8 * e),
                "a_lat_oscillation": str(0.01 + 0.03 * mu),
                "a_lat_rms": str(0.2 + 0.01 * mu),
                "unevenness": unevenness,
            }
        )
    return rows


def _drawn(fig):
    fig.canvas.draw()
    return {ax.get_title(): ax for ax in fig.axes}


def _tick_texts(ax) -> list[str]:
    lo, hi = sorted(ax.get_ylim())
    return [
        t.get_text()
        for t in ax.get_yticklabels()
        if t.get_text() and lo <= t.get_position()[1] <= hi
    ]


@pytest.mark.parametrize(
    "errors",
    [
        [0.008, 0.009, 0.011, 0.015, 0.022],  # within a factor 3
        [0.001, 0.004, 0.02, 0.1, 0.3],  # over two decades
    ],
)
def test_fig12_summary_panels_label_their_ticks_in_plain_decimals(tmp_path, errors):
    fig = sweep_plots.fig12(_fig12_rows(tmp_path, errors, "table5"), ["friction"])
    panels = _drawn(fig)
    for title in ("Tracking error against μ", "Lateral-acceleration spread against μ"):
        texts = _tick_texts(panels[title])
        assert len(texts) >= 2, (title, texts)
        assert all(PLAIN_DECIMAL.match(t) for t in texts), (title, texts)
    # the legends speak words, not the CSV's column names
    legend = [t.get_text() for t in panels["Tracking error against μ"].get_legend().get_texts()]
    assert legend == ["RMS tracking error", "steady RMS tracking error"]
    figures.pyplot().close(fig)


def test_fig12_names_table5_surfaces_only_on_that_ground(tmp_path):
    rows = _fig12_rows(tmp_path, [0.01, 0.02], "table5")
    titles = [ax.get_title(loc="left") for ax in sweep_plots.fig12(rows, ["friction"]).axes]
    assert "μ = 0.2: smooth" in titles and "μ = 0.4: medium-friction" in titles
    flat = [{**r, "unevenness": "flat"} for r in rows]
    fig = sweep_plots.fig12(flat, ["friction"])
    titles = [ax.get_title(loc="left") for ax in fig.axes]
    assert "μ = 0.2" in titles and not any("smooth" in t for t in titles)
    assert "Table 5" not in fig.get_suptitle() + " ".join(ax.get_xlabel() for ax in fig.axes)
    assert "flat floor" in fig.get_suptitle()


IDS = {"plant": "dynamic", "asymmetry": "symmetric", "friction": 0.8}


@pytest.mark.parametrize(
    ("ids", "words"),
    [
        ({**IDS, "unevenness": "table5"}, "μ=0.8, surface=table5 (Table 5: very rough)"),
        ({**IDS, "unevenness": "table5", "friction": 0.5}, "μ=0.5, surface=table5"),
        ({**IDS, "unevenness": "flat"}, "μ=0.8 (adhesion limit), flat floor"),
        (
            {**IDS, "unevenness": "flat", "plant": "kinematic"},
            "μ=0.8, flat floor (neither acts on the no-slip plant)",
        ),
    ],
)
def test_a_title_names_table5_surfaces_only_where_they_apply(ids, words):
    assert figures.ground_words(ids) == words


def test_every_label_of_a_sweep_metric_figure_has_words_and_a_unit():
    rows = [
        {
            "friction": mu,
            "seed": s,
            "status": "ok",
            "rms_error": 0.01 * float(mu) + int(s) * 1e-3,
            "rms_error_steady": 0.02,
            "max_error": 0.05,
            "a_lat_oscillation": 0.03,
            "min_clearance": 0.2,
            "turn_radius_asymmetry": 0.1,
        }
        for mu in ("0.2", "0.8")
        for s in ("0", "1")
    ]
    fig = sweep_plots.sweep_metric_figure(rows, ["friction", "seed"], "friction")
    labels = [ax.get_ylabel() for ax in fig.axes if ax.get_visible()]
    assert labels[:2] == ["RMS tracking error [m]", "steady RMS tracking error [m]"]
    assert all(re.search(r"\[.+\]$", label) and not COLUMN.search(label) for label in labels)
    assert {ax.get_xlabel() for ax in fig.axes if ax.get_visible()} == {"friction μ [-]"}
    figures.pyplot().close(fig)


def test_every_metric_a_figure_draws_has_words_and_a_unit():
    drawn = {
        *figures.SWEEP_METRICS,
        "a_lat_rms",
        *(m for group in population_plots.POPULATION_METRICS.values() for m in group),
    }
    for metric in drawn:
        label = figures.metric_label(metric)
        assert not COLUMN.search(label) and label.endswith("]"), label


def test_aggregation_removes_only_its_own_figures_it_did_not_draw(tmp_path):
    for name in (
        "fig12_lateral_acceleration.png",
        "fig12_lateral_acceleration.svg",
        "sweep_seed.png",
        "sweep_friction.png",
        "sweep_notes.png",
        "mine.png",
    ):
        (tmp_path / name).write_text("x")
    removed = sweep_plots.remove_stale_figures(
        tmp_path, [sweep_plots.FIG12_STEM, "sweep_seed", "sweep_friction"], ["sweep_friction"]
    )
    assert sorted(p.name for p in removed) == [
        "fig12_lateral_acceleration.png",
        "fig12_lateral_acceleration.svg",
        "sweep_seed.png",
    ]
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "mine.png",
        "sweep_friction.png",
        "sweep_notes.png",
    ]


@pytest.mark.parametrize(
    ("key", "label"),
    [
        ("friction", "friction μ [-]"),
        ("asymmetry.steer_misalignment_deg", "steer misalignment [deg]"),
        ("asymmetry.rear_stiffness_right", "rear stiffness right [-]"),
        ("sim.duration", "duration [s]"),
    ],
)
def test_a_swept_key_reads_as_words_with_its_unit(key, label):
    assert figures.key_label(key) == label
