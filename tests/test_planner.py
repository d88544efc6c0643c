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
    jerk_limited,
    make_reference,
    max_jerk_of,
    sample_dubins,
)

CONF = Path(__file__).resolve().parents[1] / "conf" / "obstacles"


def _map(name):
    d = yaml.safe_load((CONF / f"{name}.yaml").read_text())
    return make_map(
        name, d["start"], d["goal"], d["obstacles"], keep_out=0.4, bounds=d.get("bounds")
    )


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


def test_reference_is_jerk_limited(reference):
    """The reference's acceleration vector changes by at most max_jerk * dt between samples
    (so it is continuous at the control rate), the stop at home included; before the bound,
    it stepped between +-0.4 m/s^2 and 0 (186 jumps over 0.1 m/s^2 on shapes)."""
    m, p, ref = reference
    assert max_jerk_of(ref.values, ref.t[1] - ref.t[0]) <= p.max_jerk
    jumps = np.hypot(*np.diff(ref.values[:, 4:6], axis=0).T)
    assert (jumps > 0.1).sum() == 0
    unbounded = make_reference(m, PlannerParams(max_jerk=None), dt=0.01, duration=100.0)
    assert max_jerk_of(unbounded.values, 0.01) > 10 * p.max_jerk  # what the bound removes


@settings(max_examples=60, deadline=None)
@given(
    raw=st.lists(st.floats(0.0, 4.0), min_size=7, max_size=7),
    a=st.floats(0.1, 0.6),
    width=st.floats(0.05, 0.6),
    start=st.floats(0.0, 1.0),
)
def test_jerk_limiting_keeps_every_limit_and_stops_at_the_end(raw, a, width, start):
    """On a random curvature: the smoothed profile never exceeds the plain profile (so every
    speed, lateral and stopping limit holds), keeps |dv^2/ds| <= 2 a, changes its tangential
    acceleration by at most 4 a ds / width per sample (continuous), and is at rest at the
    sample it was asked to stop at (the last, or one before for the easing), not before."""
    from ackermann.core.planner import speed_profile, stop_margin

    ds = 0.01
    s = np.arange(0, 6.0, ds)
    kappa = np.interp(s, np.linspace(0, 6.0, 7), raw)
    p = PlannerParams(max_acceleration=a, start_speed=start)
    plain = speed_profile(kappa, ds, p)
    early = 1 if width >= 0.02 else 0
    moved = speed_profile(kappa, ds, p, stop_beyond=stop_margin(width, ds, early))
    out = jerk_limited(moved, ds, a, width, early)
    assert np.all(out <= plain * (1 + 1e-9) + 1e-12)
    q = out**2
    assert np.abs(np.diff(q)).max() <= 2 * a * ds * (1 + 1e-9) + 1e-15
    stop = len(out) - 1 - early
    accel = np.diff(q[: stop + 1]) / (2 * ds)  # up to rest (the easing, in time, ends it)
    box = max(1, round(width / ds))
    box += 1 - box % 2
    assert np.abs(np.diff(accel)).max() <= 4 * a * ds / (box * ds) * (1 + 1e-6) + 1e-12
    stop = len(out) - 1 - early
    assert np.all(out[stop:] == 0.0) and np.all(out[1:stop] > 0.0)


def test_unreachable_goal_says_where_it_got_stuck():
    ring = [
        {
            "name": f"W{k}",
            "type": "circle",
            "center": [5 + 1.2 * math.cos(a), 1.2 * math.sin(a)],
            "radius": 0.5,
        }
        for k, a in enumerate(np.linspace(0, 2 * math.pi, 10, endpoint=False))
    ]
    m = make_map("walled", [0, 0], [5, 0], ring, keep_out=0.3)
    with pytest.raises(MapError, match=r"cannot reach .*stuck at \("):
        make_reference(m, PlannerParams(), dt=0.01, duration=60.0)


def test_a_traction_aware_reference_stays_within_its_share_of_adhesion():
    """With mu = 0.1 (Traction: grip 0.981 m/s^2, 45% of the weight on the driven axle), the
    reference's lateral acceleration stays within friction_share * mu g and its tangential
    acceleration within friction_share * mu g * lf / l; without it, the planner's own limits."""
    from ackermann.core.planner import Traction

    m = _map("shapes")
    p = PlannerParams()
    traction = Traction(grip=0.1 * 9.81, drive_load=0.449)
    for t, (lat_max, tan_max) in ((None, (0.5, 0.4)), (traction, traction.limits(p))):
        ref = make_reference(m, p, dt=0.01, duration=150.0, traction=t)
        v = ref.values
        speed = np.hypot(v[:, 2], v[:, 3])
        moving = speed > 0.05
        tangential = (v[:, 2] * v[:, 4] + v[:, 3] * v[:, 5])[moving] / speed[moving]
        lateral = (v[:, 2] * v[:, 5] - v[:, 3] * v[:, 4])[moving] / speed[moving]
        assert np.abs(lateral).max() <= lat_max * 1.02
        assert np.abs(tangential).max() <= tan_max * 1.02
    assert traction.limits(p) == pytest.approx((0.5 * 0.981, 0.5 * 0.981 * 0.449))


@pytest.mark.parametrize(
    "max_jerk, max_acceleration", [(0.5, 0.4), (1.0, 0.4), (40.0, 0.4), (100.0, 0.4), (50.0, 0.05)]
)
def test_a_jerk_bound_of_any_size_still_brings_the_reference_home(max_jerk, max_acceleration):
    """Small and large bounds alike: the reference ends at rest at home, at a finite arrival
    time within the run, keeping its bound and its own derivatives consistent."""
    m = _map("shapes")
    p = PlannerParams(max_jerk=max_jerk, max_acceleration=max_acceleration)
    ref = make_reference(m, p, dt=0.01, duration=200.0)
    v = ref.values
    assert ref.arrival_time < 200.0
    assert v[-1, :2] == pytest.approx(m.start, abs=1e-9) and np.all(v[-1, 2:] == 0.0)
    assert max_jerk_of(v, 0.01) <= max_jerk
    velocity = (v[2:, :2] - v[:-2, :2]) / 0.02
    assert np.abs(velocity - v[1:-1, 2:4]).max() < 2e-3


def test_an_absurdly_small_jerk_bound_is_refused_on_one_line_not_by_the_memory():
    """max_jerk = 1e-6 m/s^3 would ask for a smoothing window of 1,600 km (it took 24 GB and
    the OOM killer): the window is held to the course's length, and the bound is refused."""
    with pytest.raises(
        MapError,
        match=r"cannot keep the reference's jerk within planner\."
        r"max_jerk = 1e-06",
    ):
        make_reference(_map("shapes"), PlannerParams(max_jerk=1e-6), dt=0.01, duration=20.0)
