"""The reference trajectory: Dubins turns, feasibility, clearance, derivatives."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from ackermann.core.geometry import MapError, make_map
from ackermann.core.planner import (
    PlannerParams,
    dubins_words,
    make_reference,
    sample_dubins,  # fmt: skip
)

CONF = Path(__file__).resolve().parents[1] / "conf" / "obstacles"


def _map(name):
    d = yaml.safe_load((CONF / f"{name}.yaml").read_text())
    return make_map(name, d["start"], d["goal"], d["obstacles"], keep_out=0.4,
                    bounds=d.get("bounds"))  # fmt: skip


@settings(max_examples=60, deadline=None)
@given(x=st.floats(-3, 3), y=st.floats(-3, 3), h0=st.floats(-4, 4), h1=st.floats(-4, 4))
def test_every_dubins_word_ends_at_the_target_pose(x, y, h0, h1):
    start, end = (0.0, 0.0, h0), (x, y, h1)
    words = dubins_words(start, end, 0.7)
    assert words  # LSL/RSR always exist
    for word, lengths in words:
        pts = sample_dubins(start, word, lengths, 0.7, 0.01)
        assert pts[-1, :2] == pytest.approx(end[:2], abs=1e-6)
        assert math.cos(pts[-1, 2] - h1) == pytest.approx(1.0, abs=1e-9)
        # curvature of the sampled path never exceeds 1/radius
        step = np.linalg.norm(np.diff(pts[:, :2], axis=0), axis=1)
        assert np.all(np.abs(np.diff(pts[:, 2])) <= step / 0.7 * (1 + 1e-4) + 1e-12)  # chord < arc


@pytest.fixture(scope="module", params=["shapes", "dense", "none"])
def reference(request):
    m = _map(request.param)
    p = PlannerParams()
    return m, p, make_reference(m, p, dt=0.01, duration=100.0)


def test_reference_goes_out_and_comes_home(reference):
    m, p, ref = reference
    xy = ref.values[:, :2]
    assert xy[0] == pytest.approx(m.start, abs=1e-9)
    assert xy[-1] == pytest.approx(m.start, abs=1e-9)
    assert np.min(np.linalg.norm(xy - np.asarray(m.goal), axis=1)) < 0.05
    assert ref.goal_time < ref.arrival_time < 100.0


def test_reference_is_feasible(reference):
    """Checked on the reference the controller gets (its x, y derivatives), not the planner's
    own intermediate curvature."""
    m, p, ref = reference
    v = ref.values
    speed = np.hypot(v[:, 2], v[:, 3])
    assert speed.max() <= p.max_speed + 1e-9
    assert abs(speed[0] - p.start_speed) < 1e-3  # |dx/ds| = 1 up to the resampling
    moving = speed > 1e-3
    cross = np.abs(v[:, 2] * v[:, 5] - v[:, 3] * v[:, 4])[moving]
    kappa = cross / speed[moving] ** 3
    a_lat = cross / speed[moving]
    assert kappa.max() <= p.max_curvature * (1 + 1e-6)
    assert a_lat.max() <= p.max_lateral_acceleration * (1 + 1e-3)
    # on straight stretches (curvature below 0.05 1/m) the reference reaches >= 0.6 m/s
    assert speed[moving][kappa < 0.05].max() >= 0.6
    # the path keeps its clearance from obstacles and walls
    assert np.min(m.signed_distance(ref.path)) >= 0.8 * p.clearance


def test_reference_derivatives_are_consistent(reference):
    _, _, ref = reference
    dt = ref.t[1] - ref.t[0]
    v = ref.values
    # central differences of position reproduce the velocity
    dx = (v[2:, :2] - v[:-2, :2]) / (2 * dt)
    assert np.abs(dx - v[1:-1, 2:4]).max() < 5e-3
    # the acceleration integrates to the velocity's change over every 0.1 s window (the
    # tangential part is piecewise constant, so pointwise differences jump at its switches)
    area = np.cumsum(0.5 * (v[1:, 4:6] + v[:-1, 4:6]) * dt, axis=0)
    area = np.vstack([np.zeros((1, 2)), area])
    window = 10
    change = v[window:, 2:4] - v[:-window, 2:4]
    integral = area[window:] - area[:-window]
    assert np.abs(change - integral).max() < 1e-2


def test_unreachable_goal_says_where_it_got_stuck():
    ring = [{"name": f"W{k}", "type": "circle",
             "center": [5 + 1.2 * math.cos(a), 1.2 * math.sin(a)], "radius": 0.5}
            for k, a in enumerate(np.linspace(0, 2 * math.pi, 10, endpoint=False))]  # fmt: skip
    m = make_map("walled", [0, 0], [5, 0], ring, keep_out=0.3)
    with pytest.raises(MapError, match=r"cannot reach .*stuck at \("):
        make_reference(m, PlannerParams(), dt=0.01, duration=60.0)
