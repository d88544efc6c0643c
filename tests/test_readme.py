"""The README's Python example runs as printed, and gives the command's numbers."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

from ackermann.cli.runner import compose
from ackermann.conf.assembly import build_simulation

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


@pytest.mark.slow
def test_the_python_example_runs_and_matches_the_command():
    (block,) = re.findall(r"```python\n(.*?)```", README, flags=re.S)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(block, "README.md", "exec"), {})  # noqa: S102 (the README's own code)
    lines = out.getvalue().splitlines()
    assert len(lines) == 5
    overrides = ["obstacles=dense", "plant=dynamic", "asymmetry=asymmetric"]
    setup = build_simulation(compose("simulate", overrides))
    assert setup.experiment is not None
    command = setup.experiment.run().metrics["max_error"]
    assert float(lines[0]) == command
    assert float(lines[3]) == command  # the batch's mu = 0.8 robot is the command's robot
    assert float(lines[1]) != command  # mu = 0.2 is another robot
    population = [float(v) for v in lines[4].split()]  # the same three as a population
    assert population == pytest.approx([float(v) for v in lines[1:4]], rel=1e-9)


# --- words for users ---------------------------------------------------------------------------

ROOT = Path(__file__).resolve().parents[1]
PROSE = [
    ROOT / "README.md",
    ROOT / "CONTRIBUTING.md",
    ROOT / "results" / "README.md",
    *sorted((ROOT / "docs").glob("*.md")),
]
SOURCES = [
    ROOT / "Makefile",
    *sorted((ROOT / "docs").glob("*.py")),
    *(
        p
        for folder in ("tests", "benchmarks", "cli", "core", "conf")
        for p in sorted((ROOT / folder).rglob("*"))
        if p.suffix in (".py", ".yaml")
    ),
]
# a tracker's numbers, the history of the work, a revision: what a reader cannot look up
HISTORY = re.compile(
    r"\bissues?\s+#?\d+|\bitems?\s+\d+|\bsession\b|refactor|"
    r"\bold commit|\bearlier revision",
    re.IGNORECASE,
)
REVISION = re.compile(r"\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}\b")


def _mentions(paths: list[Path], pattern: re.Pattern) -> list[str]:
    here = Path(__file__).resolve()
    return [
        f"{p.relative_to(ROOT)}:{n}: {line.strip()}"
        for p in paths
        if p.resolve() != here
        for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
        if pattern.search(line)
    ]


def test_docs_tests_and_benchmarks_speak_of_the_project_not_its_work_history():
    assert PROSE[0].is_file() and len(SOURCES) > 50  # the files are there to be read
    assert _mentions(PROSE + SOURCES, HISTORY) == []
    benchmarks = sorted(ROOT.glob("benchmarks/*.py"))
    assert _mentions(PROSE + benchmarks, REVISION) == []  # no commit to compare against
    assert [p.name for p in benchmarks if HISTORY.search(p.stem.replace("_", " "))] == []


def test_the_readme_links_to_the_headings_of_the_docs():
    """Every ``docs/x.md#anchor`` link of the README names a heading there (GitHub's anchors:
    lower case, spaces as hyphens, punctuation dropped)."""

    def anchor(heading: str) -> str:
        return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")

    links = re.findall(r"\]\((docs/[\w.]+\.md)#([^)]+)\)", README)
    assert links
    for doc, target in links:
        headings = re.findall(r"^#+ (.+)$", (ROOT / doc).read_text(), flags=re.M)
        assert target in {anchor(h) for h in headings}, (doc, target)


def test_the_readmes_animation_is_large_enough_to_read():
    from PIL import Image

    with Image.open(ROOT / "docs" / "img" / "run.gif") as gif:
        assert gif.width >= 900 and gif.height >= 300, gif.size
