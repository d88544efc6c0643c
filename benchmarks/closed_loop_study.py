"""The closed-loop results quoted in the README, recomputed: symmetric vs asymmetric plants on
both maps, the paper's literal Table 2 robot, and the friction study on the slip plant.

Run: ``python benchmarks/closed_loop_study.py`` (about a minute). Each row is one
``ackermann simulate`` configuration, built in-process from the shipped presets (presets.py,
the simulate command's defaults and overrides) and run through the core experiment; prints
Markdown tables and writes ``results/benchmarks/closed_loop_study.csv``.
"""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd
from presets import experiment, identifiers, markdown

COLUMNS = [
    "rms_error",
    "rms_error_steady",
    "max_error",
    "collisions",
    "min_clearance",
    "goal_reached",
    "returned_home",
    "steer_saturation",
    "a_lat_rms",
    "a_lat_oscillation",
]


def run(*overrides: str) -> dict:
    result = experiment(overrides).run()
    return {"overrides": " ".join(overrides), **identifiers(overrides), **result.metrics}


def table(rows: list[dict], keys: list[str]) -> str:
    return markdown(pd.DataFrame(rows)[keys + COLUMNS])


def main() -> None:
    rows = []
    print("## Symmetric vs asymmetric plant, same controller (mu = 0.8, flat floor)\n")
    study = []
    for robot in ("derived", "paper_literal"):
        for m in ("shapes", "dense"):
            for plant in ("kinematic", "dynamic"):
                trio = [
                    run(f"robot={robot}", f"obstacles={m}", f"plant={plant}", f"asymmetry={a}")
                    for a in ("symmetric", "asymmetric", "paper")
                ]
                study += trio
                for other in trio[1:]:
                    rows.append(
                        {
                            "robot": robot,
                            "map": m,
                            "plant": plant,
                            "asymmetry": other["asymmetry"],
                            "ratio_rms_error_steady": other["rms_error_steady"]
                            / trio[0]["rms_error_steady"],
                            "ratio_rms_error": other["rms_error"] / trio[0]["rms_error"],
                        }
                    )
    print(table(study, ["robot", "map", "plant", "asymmetry"]))
    print("\nagainst the symmetric plant:\n")
    print(markdown(pd.DataFrame(rows), digits=2))
    print("\n## Friction study on the slip plant (shapes map)\n")
    fric = []
    for surface in ("flat", "table5"):
        for mu in (0.1, 0.2, 0.4, 0.6, 0.8, 0.9):
            fric.append(run("plant=dynamic", f"friction={mu}", f"surface={surface}"))
    print(table(fric, ["unevenness", "friction", "surface"]))
    gentle = run(
        "plant=dynamic",
        "friction=0.1",
        "planner.max_acceleration=0.15",
        "planner.max_lateral_acceleration=0.3",
        "controller.max_acceleration=0.4",
    )
    print(
        "\nmu = 0.1 with a gentler reference (planner.max_acceleration=0.15 "
        "planner.max_lateral_acceleration=0.3 controller.max_acceleration=0.4):\n"
    )
    print(table([gentle], ["friction", "surface"]))
    out = Path(os.environ.get("ACKERMANN_RESULTS", "results")) / "benchmarks"
    out.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(study + fric + [gentle]).to_csv(out / "closed_loop_study.csv", index=False)
    print(f"\nwritten: {out / 'closed_loop_study.csv'}")


if __name__ == "__main__":
    main()
