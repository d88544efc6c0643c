"""The size of a base install (no extras): a fresh virtual environment with
``pip install .`` from this checkout, measured on disk, with its largest packages.

Run: python benchmarks/install_size.py [--extra train]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def size(path: Path) -> int:
    total = 0
    for folder, _, files in os.walk(path):
        for name in files:
            p = os.path.join(folder, name)
            if not os.path.islink(p):
                total += os.path.getsize(p)
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--extra", default="", help="an extra to add, e.g. train")
    args = parser.parse_args()
    target = f"{ROOT}[{args.extra}]" if args.extra else str(ROOT)
    with tempfile.TemporaryDirectory() as tmp:
        venv = Path(tmp) / "venv"
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run(
            [str(venv / "bin" / "python"), "-m", "pip", "install", "-q", target], check=True
        )
        empty = Path(tmp) / "empty"
        subprocess.run([sys.executable, "-m", "venv", str(empty)], check=True)
        site = next((venv / "lib").glob("python*/site-packages"))
        packages = sorted(((size(p), p.name) for p in site.iterdir() if p.is_dir()), reverse=True)
        total, bare = size(venv), size(empty)
        ok = subprocess.run(
            [
                str(venv / "bin" / "python"),
                "-c",
                "import importlib.util as u; print(u.find_spec('torch') is None)",
            ],
            capture_output=True,
            text=True,
        ).stdout.strip()
    print(f"install: pip install {'.[' + args.extra + ']' if args.extra else '.'}")
    print(
        f"environment: {total / 1e6:.0f} MB ({(total - bare) / 1e6:.0f} MB above an empty "
        f"venv of {bare / 1e6:.0f} MB); torch absent: {ok}"
    )
    print("largest packages: " + ", ".join(f"{n} {s / 1e6:.0f} MB" for s, n in packages[:8]))


if __name__ == "__main__":
    main()
