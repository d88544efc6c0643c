"""The "at the limits" results quoted in the README and docs/controller.md, recomputed:
every Table 5 surface driven, and what each of this model's limits does.

Run: ``python benchmarks/limits_study.py`` (about two minutes on 2 cores). Each row is one
``ackermann simulate`` configuration (presets.py: the shipped presets with the command's
overrides), run through the core experiment; prints Markdown tables and writes
``results/benchmarks/limits_study.csv``.

1. Every Table 5 mu (0.1 ... 0.9) x both maps x both plants x symmetric and asymmetric robot
   x flat and ``table5`` surfaces, with the defaults (traction-aware tracking, jerk-limited
   reference): how each run ended.
2. mu = 0.1 (Table 5's "very smooth"), slip plant, flat floor: the defaults against
   ``controller.traction_aware=false`` and against that with ``planner.max_jerk=null`` too
   (neither limit).
3. The reference itself: its largest jerk and its arrival time, with and without the bound.
4. How mu reaches a flat floor's tracking: every mu x both maps, the symmetric robot on the
   slip plant, on the no-slip plant (no adhesion limit: what changes there is the reference's
   and the law's doing) and on the slip plant with traction-aware tracking off (the
   reference and the law then ignore mu: what changes there is the tires').
"""

from __future__ import annotations

import itertools
import os
from pathlib import Path

import pandas as pd
from presets import experiment, identifiers, markdown

from ackermann.core.planner import max_jerk_of

FRICTIONS = (0.1, 0.2, 0.4, 0.6, 0.8, 0.9)
COLUMNS = ["outcome", "rms_error_steady", "max_error", "min_clearance", "first_collision_time"]


def run(*overrides: str) -> dict:
    result = experiment(list(overrides)).run()
    return {"overrides": " ".join(overrides), **identifiers(list(overrides)), **result.metrics}


def main() -> None:
    rows = []
    print("## 1. Every Table 5 surface, the defaults\n")
    for mu, m, plant, a, surface in itertools.product(
        FRICTIONS,
        ("shapes", "dense"),
        ("kinematic", "dynamic"),
        ("symmetric", "asymmetric"),
        ("flat", "table5"),
    ):
        rows.append(
            {
                "study": "every surface",
                **run(
                    f"friction={mu}",
                    f"obstacles={m}",
                    f"plant={plant}",
                    f"asymmetry={a}",
                    f"surface={surface}",
                ),
            }
        )
    every = pd.DataFrame(rows)
    summary = (
        every.groupby("friction")
        .agg(
            runs=("outcome", "size"),
            completed=("outcome", lambda o: int((o == "completed").sum())),
            collided=("outcome", lambda o: int((o == "collided").sum())),
            least_clearance=("min_clearance", "min"),
            rms_error_steady_mean=("rms_error_steady", "mean"),
        )
        .reset_index()
    )
    print(markdown(summary))

    print("\n## 2. mu = 0.1, slip plant, flat floor: what each limit does\n")
    variants = {
        "defaults": [],
        "traction-aware off": ["controller.traction_aware=false"],
        "traction-aware off, no jerk bound": [
            "controller.traction_aware=false",
            "planner.max_jerk=null",
        ],
    }
    ablation = []
    for (name, extra), m, a in itertools.product(
        variants.items(), ("shapes", "dense"), ("symmetric", "asymmetric")
    ):
        r = run("friction=0.1", "plant=dynamic", f"obstacles={m}", f"asymmetry={a}", *extra)
        ablation.append({"study": "ablation", "variant": name, **r})
    table = pd.DataFrame(ablation)
    print(markdown(table[["variant", "map", "asymmetry", *COLUMNS]]))

    print("\n## 3. The reference: largest jerk and arrival home\n")
    refs = []
    for m, bound in itertools.product(("shapes", "dense"), ("5.0", "null")):
        exp = experiment([f"obstacles={m}", f"planner.max_jerk={bound}"])
        assert exp.reference is not None
        refs.append(
            {
                "map": m,
                "planner.max_jerk": bound,
                "largest jerk [m/s^3]": max_jerk_of(exp.reference.values, exp.sim.dt),
                "arrival [s]": exp.reference.arrival_time,
            }
        )
    print(markdown(pd.DataFrame(refs), digits=2))

    print("\n## 4. Through which term mu reaches a flat floor's tracking (symmetric robot)\n")
    terms = []
    for mu, m in itertools.product(FRICTIONS, ("shapes", "dense")):
        reference = experiment([f"friction={mu}", f"obstacles={m}"]).reference
        assert reference is not None
        for name, extra in (
            ("slip plant", ["plant=dynamic"]),
            ("no-slip plant", ["plant=kinematic"]),
            ("slip, traction-aware off", ["plant=dynamic", "controller.traction_aware=false"]),
        ):
            r = run(f"friction={mu}", f"obstacles={m}", *extra)
            terms.append(
                {
                    "study": "mu terms",
                    "variant": name,
                    "arrival, aware [s]": reference.arrival_time,
                    **r,
                }
            )
    wide = (
        pd.DataFrame(terms)
        .pivot_table(
            index=["friction", "map", "arrival, aware [s]"],
            columns="variant",
            values="rms_error_steady",
            sort=False,
        )
        .reset_index()
    )
    print(markdown(wide))
    print(
        "\n(the no-slip plant has no adhesion limit: what mu does there is the reference's "
        "and the law's; with traction-aware tracking off the reference and the law ignore "
        "mu: what it does there is the tires')"
    )

    out = Path(os.environ.get("ACKERMANN_RESULTS", "results")) / "benchmarks"
    out.mkdir(parents=True, exist_ok=True)
    pd.concat([every, table, pd.DataFrame(terms)]).to_csv(out / "limits_study.csv", index=False)
    print(f"\nwritten: {out / 'limits_study.csv'}")


if __name__ == "__main__":
    main()
