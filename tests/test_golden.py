"""Regression against recorded outputs (``data/closed_loop_golden.json``, see ``golden.py``):
the shipped configurations (plain and every compensation kind, both maps and plants), a
residual network, a Python correction hook and the training data give what was recorded:
bit for bit on a case's own platform, within ``golden.REL_TOL`` on any other CPU."""

from __future__ import annotations

import json
from pathlib import Path

import golden
import pytest

GOLDEN_FILE = Path(__file__).parent / "data" / "closed_loop_golden.json"
GOLDEN = json.loads(GOLDEN_FILE.read_text())
DEFAULT_CASE = "obstacles=shapes plant=kinematic asymmetry=symmetric compensation=none"
SLIP_CASE = "obstacles=shapes plant=dynamic asymmetry=symmetric compensation=none"


@pytest.mark.parametrize("overrides", sorted(GOLDEN["runs"]))
def test_shipped_configuration_gives_the_recorded_run(overrides):
    metrics, arrays = golden.run_case(overrides)
    assert golden.case_mismatches(GOLDEN["runs"][overrides], metrics, arrays) == []


@pytest.mark.parametrize("case", golden.EXTRA_CASES)
def test_network_hook_and_training_data_give_the_recorded_arrays(case):
    entry = GOLDEN["extra"][case]
    exact = golden.same_platform(entry["recorded_with"])
    assert golden.array_mismatches(golden.extra_arrays(case), entry, exact) == []


@pytest.mark.parametrize(
    "perturbation",
    [
        "robot.mass=1.41765",  # 1e-4 of the 1.4175 kg robot (moves a metric by 2.7e-5)
        "controller.kp=7.800078",  # 1e-5 of the default 7.8 1/s^2
        "asymmetry.steer_misalignment_deg=0.0001",  # a ten-thousandth of a degree
    ],
)
def test_the_tolerance_catches_a_real_change(perturbation):
    """Off the recording platform the comparison is by tolerance: it must still fail a run of
    a slightly changed robot or law (and pass the unchanged run compared the same way)."""
    entry = GOLDEN["runs"][SLIP_CASE]
    metrics, arrays = golden.run_case(f"{SLIP_CASE} {perturbation}")
    assert golden.case_mismatches(entry, metrics, arrays, exact=False) != []
    metrics, arrays = golden.run_case(SLIP_CASE)
    assert golden.case_mismatches(entry, metrics, arrays, exact=False) == []


def test_bit_identity_is_asked_only_of_the_recording_platform(monkeypatch):
    """The platform key holds the CPU numba compiles for: a case recorded for another CPU
    (same architecture, numpy and numba) is compared by tolerance, not bit for bit."""
    here = golden.this_platform()
    assert {"machine", "cpu", "cpu_features", "host_cpu", "libc", "numpy", "numba"} <= set(here)
    assert golden.same_platform(here)
    assert not golden.same_platform({**here, "cpu": "some-other-cpu"})
    assert not golden.same_platform({**here, "cpu_features": "0" * 12})
    assert not golden.same_platform({**here, "host_cpu": "another-host"})  # its libm differs
    monkeypatch.setattr(golden.numba.config, "CPU_NAME", "generic")
    assert golden.this_platform()["cpu"] == "generic"


def test_re_recording_one_case_leaves_the_others(tmp_path):
    """record_golden.py --only re-records the cases it names, with this platform, and keeps
    every other entry (and its platform) as it was."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "record_golden", Path(__file__).parent / "data" / "record_golden.py"
    )
    assert spec is not None and spec.loader is not None
    record = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(record)
    copy = tmp_path / "golden.json"
    old = json.loads(GOLDEN_FILE.read_text())
    old["runs"][DEFAULT_CASE]["recorded_with"] = {"machine": "elsewhere"}
    for entry in old["runs"].values():
        entry["recorded_with"] = {**entry["recorded_with"], "commit": "before"}
    copy.write_text(json.dumps(old))
    record.main(["--file", str(copy), "--only", DEFAULT_CASE])
    new = json.loads(copy.read_text())
    assert set(new["runs"]) == set(old["runs"]) and new["extra"] == old["extra"]
    for case, entry in new["runs"].items():
        if case == DEFAULT_CASE:
            assert golden.same_platform(entry["recorded_with"])
        else:
            assert entry == old["runs"][case]
