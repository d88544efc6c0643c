"""The standard manoeuvres on the asymmetric robot: which trackers pass the double lane
change, and what each manoeuvre's left/right asymmetry index shows.

1. The ISO 3888-1 lane change (``scenario=double_lane_change``, its shipped keys: 1 m/s
   entry, the track at 0.1 scale) for every shipped tracker preset, on the symmetric and the
   asymmetric robot, both plants; the flatness law also with the observer
   (``compensation=observer``). Each run is left-first and mirrored right-first.
2. Every manoeuvre at its shipped keys on the asymmetric preset, both plants, the default
   tracker where it is closed loop: each headline metric left, right and its index.

Run: ``python benchmarks/manoeuvre_study.py`` (about a minute once compiled). Prints Markdown
tables (docs/results.md, "Standard manoeuvres").
"""

from __future__ import annotations

import pandas as pd
from presets import markdown, setup

from ackermann.core.manoeuvres import run_closed, run_open

TRACKERS = (
    ("feedback_linearization", []),
    ("feedback_linearization + observer", ["compensation=observer"]),
    ("paper_fl", []),
    ("pure_pursuit", []),
    ("stanley", []),
    ("lqr", []),
    ("mppi", []),
)
HEADLINE = {
    "step_steer": ("yaw_rate_steady", "response_time", "rise_time"),
    "sine_with_dwell": ("yaw_rate_peak", "yaw_rate_ratio_early", "lateral_displacement"),
    "constant_radius": ("understeer_gradient", "steer_offset", "rms_radius_error"),
    "double_lane_change": ("max_error", "max_lateral_acceleration", "max_yaw_rate"),
}


def run(overrides: list[str]) -> dict[str, float]:
    """The metrics table of ``ackermann simulate <overrides>`` for a manoeuvre."""
    s = setup(overrides)
    assert s.manoeuvre is not None
    if s.manoeuvre.loop == "closed":
        result = run_closed(s.manoeuvre, s.experiments)  # type: ignore[arg-type]
    else:
        result = run_open(
            s.manoeuvre,  # type: ignore[arg-type]
            s.plant,
            s.robot,
            duration=s.sim.duration,
            initial=s.plant.initial_state(1, v_x=s.sim.v_x0),
        )
    return result.table()


def lane_change() -> pd.DataFrame:
    rows = []
    for plant in ("kinematic", "dynamic"):
        for asymmetry in ("symmetric", "asymmetric"):
            for name, extra in TRACKERS:
                preset = name.split(" ")[0]
                t = run(
                    ["scenario=double_lane_change", f"plant={plant}", f"asymmetry={asymmetry}",
                     f"controller={preset}", *extra]
                )  # fmt: skip

                def pair(m: str, scale: float = 1.0, t: dict = t) -> str:
                    return f"{scale * t[m + '_left']:.1f} / {scale * t[m + '_right']:.1f}"

                passed = " / ".join("yes" if t[f"passed_{s}"] else "no" for s in ("left", "right"))
                rows.append(
                    {
                        "plant": plant,
                        "asymmetry": asymmetry,
                        "tracker": name,
                        "passed (L/R)": passed,
                        "cones hit (L/R)": pair("cones_hit").replace(".0", ""),
                        "min cone clearance [mm] (L/R)": pair("min_cone_clearance", 1e3),
                        "max error [mm] (L/R)": pair("max_error", 1e3),
                    }
                )
    return pd.DataFrame(rows)


def indices() -> pd.DataFrame:
    rows = []
    for plant in ("kinematic", "dynamic"):
        for name, metrics in HEADLINE.items():
            t = run([f"scenario={name}", f"plant={plant}", "asymmetry=asymmetric"])
            for m in metrics:
                rows.append(
                    {
                        "plant": plant,
                        "manoeuvre": name,
                        "metric": m,
                        "left": t[f"{m}_left"],
                        "right": t[f"{m}_right"],
                        "index": t[f"{m}_asymmetry"],
                    }
                )
    return pd.DataFrame(rows)


def main() -> None:
    print("## The double lane change at 1 m/s\n")
    print(markdown(lane_change()))
    print("\n## Left/right on the asymmetric preset\n")
    print(markdown(indices(), digits=3))


if __name__ == "__main__":
    main()
