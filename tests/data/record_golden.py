r"""Record closed_loop_golden.json, or re-record some of its cases (only after a change meant to
alter their numbers; say which in the commit). Each case keeps the platform it was recorded
on (tests/golden.py), so re-recording one case leaves every other entry as it was.

  python tests/data/record_golden.py              # every case, on this platform
  python tests/data/record_golden.py --only 'obstacles=dense robot=paper_literal \
      asymmetry=asymmetric'                    # one case (repeat --only for more)
  python tests/data/record_golden.py --only hook  # an extra: network, hook, training_data
"""

from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
import golden  # noqa: E402 (tests/golden.py: the cases and how they are compared)


def configurations() -> list[list[str]]:
    maps, plants = ["shapes", "dense"], ["kinematic", "dynamic"]
    asymmetries = ["symmetric", "asymmetric", "paper"]
    kinds = ["none", "integral", "observer", "observer_integral", "oracle"]
    combos = [
        [f"obstacles={m}", f"plant={p}", f"asymmetry={a}", f"compensation={c}"]
        for m, p, a, c in itertools.product(maps, plants, asymmetries, kinds)
    ]
    paper_law = [  # the paper's law, which reproduces the paper's figures, with the
        # observer of its era (3 s): these runs are the earlier recordings of the default
        [
            f"obstacles={m}",
            f"plant={p}",
            f"asymmetry={a}",
            f"compensation={c}",
            "controller=paper_fl",
            *(["compensation.observer_time_constant=3.0"] if c == "observer" else []),
        ]
        for m, p, a, c in itertools.product(
            maps, plants, ["symmetric", "asymmetric"], ["none", "observer"]
        )
    ]
    others = [
        [
            "obstacles=shapes",
            "plant=dynamic",
            "surface=table5",
            "friction=0.3",
            "seed=3",
            "asymmetry=asymmetric",
        ],
        ["obstacles=dense", "robot=paper_literal", "asymmetry=asymmetric"],
        [
            "obstacles=shapes",
            "scenario.initial_offset=0.2",
            "scenario.initial_heading_offset=0.1",
            "seed=5",
            "compensation=observer_integral",
            "compensation.integral_gain=0.3",
        ],
    ]
    return combos + paper_law + others


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--file", type=Path, default=HERE / "closed_loop_golden.json")
    parser.add_argument(
        "--only",
        action="append",
        default=[],
        help="a case to re-record (its overrides, or an extra case's name); "
        "repeatable; default every case",
    )
    args = parser.parse_args(argv)
    old = json.loads(args.file.read_text()) if args.file.is_file() else {}
    # a whole recording holds the current cases only; --only keeps the others as recorded
    runs = dict(old.get("runs", {})) if args.only else {}
    extra = dict(old.get("extra", {})) if args.only else {}
    cases = [" ".join(c) for c in configurations()]
    unknown = [c for c in args.only if c not in cases and c not in golden.EXTRA_CASES]
    if unknown:
        raise SystemExit(f"record_golden.py: no case {unknown[0]!r}")
    commit = subprocess.run(
        ["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=HERE
    ).stdout.strip()
    for case in cases:
        if not args.only or case in args.only:
            print(f"recording {case}", file=sys.stderr)
            entry = golden.record_case(case)
            entry["recorded_with"]["commit"] = commit
            runs[case] = entry
    for case in golden.EXTRA_CASES:
        if not args.only or case in args.only:
            print(f"recording {case}", file=sys.stderr)
            entry = golden.record_extra(case)
            entry["recorded_with"]["commit"] = commit
            extra[case] = entry
    out = {
        "note": "closed-loop outputs of shipped configurations and extra cases: metrics "
        "(repr, sim_time left out), sha256 digests and per-column fingerprints "
        "(mean, mean magnitude, last value) of the float64 arrays, each case with "
        "the platform it was recorded on (tests/golden.py)",
        "runs": {c: runs[c] for c in sorted(runs)},
        "extra": extra,
    }
    tmp = args.file.with_name(args.file.name + ".part")
    tmp.write_text(json.dumps(out, indent=1) + "\n")
    tmp.replace(args.file)


if __name__ == "__main__":
    main()
