"""The residual-network ablation quoted in the README: does the learned correction help, and
how does it compare with classical compensation?

For each plant fidelity (kinematic, dynamic):
1. Train, as a user would on their robot, one network per plant on that plant's own data
   (random courses, never the shapes or dense maps), with the extended and with the paper's
   13 features, on the asymmetric and on the symmetric plant. The same data and training as
   ``ackermann train-residual`` (its defaults, read from the shipped presets: presets.py) through
   the core API; each run's ``residual.pt``, ``history.csv`` and ``metrics.csv`` land in
   ``<out>/networks/``.
2. Run the held-out courses, obstacles=shapes and dense, from ``--seeds`` random starts
   (scenario.initial_offset = 0.2 m, initial_heading_offset = 0.2 rad, drawn from ``seed``),
   on the symmetric and the asymmetric plant, under each compensation: none, residual
   network (extended / paper features), integral action, disturbance observer, residual +
   integral, observer + integral, and the oracle (the exact one-step residual: what a perfect
   network would give). Plus the mismatched case: the asymmetric plant's network on the
   symmetric plant.
3. Write every run to ``<out>/ablation.csv`` and print Markdown tables: mean and 95% CI
   (Student t over maps x seeds) of rms_error_steady, rms_error and max_error, and the mean
   paired change against no compensation with its 95% CI.

The same runs as CLI sweeps (README, "Residual network"; after ``ackermann train-residual``
for each asymmetry, residual.path picks each plant's own network):
  ackermann sweep asymmetry=symmetric,asymmetric obstacles=shapes,dense 'seed=range(0,10)'
      scenario.initial_offset=0.2 scenario.initial_heading_offset=0.2
      compensation=none,integral,observer,observer_integral,oracle
  ackermann sweep ... residual=on compensation=none,integral

Run: ``python benchmarks/residual_ablation.py [--plants kinematic,dynamic] [--seeds 10]``
(about 10 minutes on 2 cores for both plants).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
from presets import Training, experiment, load_network, training

from ackermann.core.residual import feature_set_name
from ackermann.core.training import save_artifact, train
from ackermann.core.training_data import Dataset, generate

METRICS = ("rms_error_steady", "rms_error", "max_error")
NETWORKS = [(a, f) for a in ("asymmetric", "symmetric") for f in ("extended", "paper")]
FMT = "%.10g"  # the CLI's CSV numbers: 10 significant digits
START = ["scenario.initial_offset=0.2", "scenario.initial_heading_offset=0.2"]
# label -> (compensation group, residual on?, network key)
ARMS = {
    "none": ("none", None),
    "residual": ("none", "extended"),
    "residual (paper 13 features)": ("none", "paper"),
    "integral action": ("integral", None),
    "disturbance observer": ("observer", None),
    "residual + integral": ("integral", "extended"),
    "observer + integral": ("observer_integral", None),
    "oracle (exact one-step residual)": ("oracle", None),
}


def train_networks(plant: str, out: Path) -> dict[tuple[str, str], Path]:
    """(asymmetry, features) -> residual.pt, trained as ``ackermann train-residual
    plant=<plant> asymmetry=<asymmetry> features=<features>`` trains it."""
    nets = {}
    datasets: dict[str, Dataset] = {}  # per asymmetry: the feature sets share the data
    for asym, features in NETWORKS:
        run_dir = out / "networks" / f"{plant}-{asym}-{features}"
        if not (run_dir / "metrics.csv").is_file():
            setup = training([f"plant={plant}", f"asymmetry={asym}", f"features={features}"])
            t0 = time.perf_counter()
            if asym not in datasets:
                s = setup.shared
                datasets[asym] = generate(
                    setup.data,
                    s.robot,
                    s.asymmetry,
                    plant_kind=s.kind,
                    dt=s.sim.dt,
                    surface=s.surface,
                    planner=s.planner,
                    gains=s.gains,
                )
            write_network(setup, datasets[asym], run_dir)
            m = pd.read_csv(run_dir / "metrics.csv").iloc[0]
            print(
                f"  trained {run_dir.name}: test R^2 {m.r2_mean:.3f} "
                f"({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
        nets[(asym, features)] = run_dir / "residual.pt"
    return nets


def write_network(setup: Training, dataset: Dataset, run_dir: Path) -> None:
    """Train on ``dataset`` and write ``residual.pt``, ``history.csv`` and (last) ``metrics.csv``
    into ``run_dir``, as train-residual writes them."""
    s = setup.shared
    t0 = time.perf_counter()
    result = train(
        dataset.select(setup.features),
        dataset.targets,
        dataset.trajectory,
        setup.features,
        setup.network,
        setup.train,
        progress=_progress,
    )
    train_time = time.perf_counter() - t0
    run_dir.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(result.history).to_csv(run_dir / "history.csv", index=False, float_format=FMT)
    meta = {
        "robot": dataclasses.asdict(s.robot),
        "asymmetry": dataclasses.asdict(s.asymmetry),
        "plant": s.kind,
        "dt": s.sim.dt,
        "choices": dict(setup.choices),
        "metrics": {k: float(v) for k, v in result.metrics.items()},
    }
    save_artifact(run_dir / "residual.pt", result, setup.network, meta)
    features = setup.features
    metrics = {
        **result.metrics,
        "train_time": train_time,
        "n_features": len(features),
        "features": "+".join(features)
        if len(features) < 6
        else feature_set_name(features) or f"{len(features)} custom",
        "plant": s.kind,
        "asymmetry": setup.choices["asymmetry"],
        "hidden": "x".join(str(h) for h in setup.network.hidden),
        "activation": setup.network.activation,
        "lr": setup.train.lr,
        "seed": setup.train.seed,
    }
    pd.DataFrame([metrics]).to_csv(run_dir / "metrics.csv", index=False, float_format=FMT)


def _progress(epoch: int, total: int, train_loss: float, validation_loss: float) -> None:
    """A line every tenth of the epochs, on stderr (as train-residual off a terminal)."""
    if epoch == total or epoch % max(1, total // 10) == 0:
        print(
            f"  epoch {epoch}/{total} train {train_loss:.4f} validation {validation_loss:.4f}",
            file=sys.stderr,
        )


def evaluate(plant: str, nets: dict, seeds: int) -> list[dict]:
    rows = []
    cases = [(asym, label, asym) for asym in ("symmetric", "asymmetric") for label in ARMS]
    cases.append(("symmetric", "residual, asymmetric plant's network", "asymmetric"))
    for m in ("shapes", "dense"):
        for asym, label, net_asym in cases:
            comp, features = ARMS.get(label, ("none", "extended"))
            overrides = [
                f"plant={plant}",
                f"asymmetry={asym}",
                f"obstacles={m}",
                f"compensation={comp}",
                *START,
            ]
            network = None
            if features is not None:
                overrides.append("residual=on")
                network = load_network(str(nets[(net_asym, features)]))[0]
            for seed in range(seeds):
                result = experiment([*overrides, f"seed={seed}"], network=network).run()
                rows.append(
                    {
                        "plant": plant,
                        "asymmetry": asym,
                        "compensation": label,
                        "map": m,
                        "seed": seed,
                        **{
                            k: result.metrics[k]
                            for k in (*METRICS, "collisions", "steer_saturation")
                        },
                    }
                )
    return rows


def _ci(values: np.ndarray) -> tuple[float, float]:
    from scipy import stats

    n = len(values)
    mean = float(np.mean(values))
    half = float(stats.t.ppf(0.975, n - 1) * np.std(values, ddof=1) / math.sqrt(n))
    return mean, half


def summary(df: pd.DataFrame) -> pd.DataFrame:
    out = []
    for (plant, asym), group in df.groupby(["plant", "asymmetry"], sort=False):
        base = group[group.compensation == "none"].set_index(["map", "seed"])
        for label, g in group.groupby("compensation", sort=False):
            g = g.set_index(["map", "seed"])
            row = {"plant": plant, "asymmetry": asym, "compensation": label, "n": len(g)}
            for k in METRICS:
                mean, half = _ci(g[k].to_numpy())
                change, chalf = _ci((g[k] / base[k] - 1.0).to_numpy())
                row[k] = (mean, half)
                row[f"{k}_change"] = (change, chalf)
            row["collisions"] = int(g.collisions.sum())
            out.append(row)
    return pd.DataFrame(out)


def markdown(s: pd.DataFrame) -> str:
    head = (
        "| plant | compensation | rms_error_steady [mm] | change | rms_error [mm] | change "
        "| max_error [mm] | change | collisions |"
    )
    lines = [head, "|" + "---|" * 9]
    for r in s.itertuples(index=False):
        cells = [f"{r.plant} {r.asymmetry}", r.compensation]
        for k in METRICS:
            mean, half = getattr(r, k)
            change, chalf = getattr(r, f"{k}_change")
            cells.append(f"{1e3 * mean:.1f} ± {1e3 * half:.1f}")
            cells.append(
                "—" if r.compensation == "none" else f"{100 * change:+.0f}% ± {100 * chalf:.0f}"
            )
        cells.append(str(r.collisions))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", default="kinematic,dynamic")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument(
        "--out",
        type=Path,
        default=Path(os.environ.get("ACKERMANN_RESULTS", "results")) / "ablation",
    )
    ap.add_argument("--retrain", action="store_true", help="train the networks again")
    args = ap.parse_args()
    if args.retrain and (args.out / "networks").exists():
        shutil.rmtree(args.out / "networks")
    rows = []
    t0 = time.perf_counter()
    for plant in args.plants.split(","):
        print(f"plant={plant}: training the networks", flush=True)
        nets = train_networks(plant, args.out)
        print(f"plant={plant}: evaluating", flush=True)
        rows += evaluate(plant, nets, args.seeds)
    df = pd.DataFrame(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    df.to_csv(args.out / "ablation.csv", index=False)
    print(f"\n{len(df)} runs in {time.perf_counter() - t0:.0f} s -> {args.out / 'ablation.csv'}\n")
    print(
        "Mean ± 95% CI over 2 held-out maps x",
        args.seeds,
        "random starts; change: mean "
        "paired change against no compensation on the same plant, ± 95% CI.\n",
    )
    print(markdown(summary(df)))
    for plant in args.plants.split(","):
        for asym, features in NETWORKS:
            m = pd.read_csv(args.out / "networks" / f"{plant}-{asym}-{features}" / "metrics.csv")
            m = m.iloc[0]
            r2 = ", ".join(f"{k[3:]} {m[k]:.3f}" for k in m.index if k.startswith("r2_"))
            nmse = ", ".join(f"{k[5:]} {m[k]:.3f}" for k in m.index if k.startswith("nmse_"))
            print(f"\nnetwork {plant}-{asym}-{features}: test R^2 {r2}; nMSE {nmse}")


if __name__ == "__main__":
    main()
