"""The residual model: features, one-step residual targets against the nominal model, the
map to command corrections (it must cancel a known injected bias), the compiled network."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import make_plant

from ackermann.core import dynamics as dyn
from ackermann.core.closed_loop import run_closed_loop
from ackermann.core.compensation import Compensation
from ackermann.core.controller import ControllerGains, TrackingLaw, track
from ackermann.core.params import AsymmetryParams, GroundParams, RobotParams
from ackermann.core.plant import pack_parameters
from ackermann.core.residual import (
    FEATURE_IDS,
    FEATURE_SETS,
    FEATURES,
    Network,
    dataset_arrays,
    feature_ids,
    feature_names,
    features_at,
    mlp_forward,
    residual_to_corrections,
)

DT = 0.01
NOMINAL = pack_parameters(RobotParams(), AsymmetryParams(), GroundParams())
GAINS = ControllerGains().pack(DT)
LAW = TrackingLaw(nominal=NOMINAL, gains=ControllerGains(), dt=DT)


def circle_reference(radius=3.0, speed=0.6, duration=30.0, dt=DT):
    """A counter-clockwise circle from the origin, heading +x, constant speed: (1, K+1, 6)."""
    t = dt * np.arange(int(round(duration / dt)) + 1)
    w = speed / radius
    a = w * t
    ref = np.column_stack(
        [
            radius * np.sin(a),
            radius * (1 - np.cos(a)),
            speed * np.cos(a),
            speed * np.sin(a),
            -speed * w * np.sin(a),
            speed * w * np.cos(a),
        ]
    )
    return ref[None]


def test_feature_sets():
    assert len(FEATURE_SETS["paper"]) == 13
    assert FEATURE_SETS["paper"] == (
        "x_ref",
        "y_ref",
        "dx_ref",
        "dy_ref",
        "ddx_ref",
        "ddy_ref",
        "e_x",
        "e_y",
        "de_x",
        "de_y",
        "psi",
        "v_x",
        "delta",
    )
    assert set(FEATURE_SETS["extended"]) >= set(FEATURE_SETS["paper"]) | {"u1", "u2"}
    assert feature_names(["v_x", "u1_lag3"]) == ("v_x", "u1_lag3")
    with pytest.raises(ValueError, match="unknown feature 'speed'"):
        feature_names(["v_x", "speed"])
    with pytest.raises(ValueError, match="must be one of"):
        feature_names("everything")


def test_features_match_hand_computation():
    state = np.array([1.0, 2.0, 0.3, 0.7, 0.1, 0.05])
    ref = np.array([1.1, 1.9, 0.6, 0.2, 0.01, -0.02])
    commands = np.zeros((5, 1, 2))
    commands[:, 0, 0] = [0.1, 0.2, 0.3, 0.4, 0.5]
    commands[:, 0, 1] = [1.0, 2.0, 3.0, 4.0, 5.0]
    names = (
        "e_x",
        "e_y",
        "de_x",
        "de_y",
        "psi",
        "v_x",
        "delta",
        "u1",
        "u2",
        "u1_lag1",
        "u1_lag4",
        "u1_lag5",
        "u2_lag2",
        "x_ref",
        "ddy_ref",
        "omega_delta",
    )
    out = np.empty(len(names))
    features_at(
        state,
        ref,
        -0.7,
        6.5,
        commands,
        4,
        0,
        feature_ids(names),
        NOMINAL,
        False,
        np.zeros((3, 4)),
        out,
    )
    got = dict(zip(names, out, strict=True))
    robot = RobotParams()
    beta = math.atan(robot.rear_distance / robot.wheelbase * math.tan(0.1))
    speed = 0.7 / math.cos(beta)
    assert got["e_x"] == pytest.approx(0.1)
    assert got["e_y"] == pytest.approx(-0.1)
    assert got["de_x"] == pytest.approx(0.6 - speed * math.cos(0.3 + beta))
    assert got["de_y"] == pytest.approx(0.2 - speed * math.sin(0.3 + beta))
    assert (got["psi"], got["v_x"], got["delta"], got["omega_delta"]) == (0.3, 0.7, 0.1, 0.05)
    assert (got["u1"], got["u2"]) == (-0.7, 6.5)
    # lag j = the command applied j periods before step 4; none before the start
    assert (got["u1_lag1"], got["u1_lag4"], got["u1_lag5"]) == (0.4, 0.1, 0.0)
    assert got["u2_lag2"] == 3.0
    assert (got["x_ref"], got["ddy_ref"]) == (1.1, -0.02)


def _record(plant, refs, initial):
    run = run_closed_loop(plant, LAW, initial, refs)
    ids = np.array([FEATURE_IDS[f] for f in FEATURES], dtype=np.int64)
    return dataset_arrays(
        run.states,
        refs,
        run.commands,
        run.commands,
        NOMINAL,
        GAINS,
        ids,
        plant.kind == "dynamic",
        LAW.nominal_substeps,
    )


def test_residual_is_zero_when_the_plant_is_the_nominal_model():
    plant = make_plant("kinematic")
    refs = circle_reference(duration=5.0)
    _, targets = _record(plant, refs, plant.initial_state(1, v_x=0.6))
    assert np.abs(targets).max() < 1e-12


def test_misalignment_residual_matches_the_kinematics():
    # a wheel offset m turns the robot at v tan(delta + m) / l instead of v tan(delta) / l
    m = math.radians(2.0)
    plant = make_plant("kinematic", AsymmetryParams(steer_misalignment_deg=2.0))
    refs = circle_reference(duration=8.0)
    initial = plant.initial_state(1, v_x=0.6)
    run = run_closed_loop(plant, LAW, initial, refs)
    _, targets = _record(plant, refs, initial)
    vx, delta = run.state("v_x")[:-1, 0], run.state("delta")[:-1, 0]
    wheelbase = RobotParams().wheelbase
    expected = vx * DT * (np.tan(delta + m) - np.tan(delta)) / wheelbase
    steady = slice(300, None)
    np.testing.assert_allclose(targets[steady, 0, 2], expected[steady], rtol=2e-2)
    # the map turns that heading residual into a wheel-angle correction of -m
    k = 500
    d_delta, du2 = residual_to_corrections(
        targets[k, 0, 2], 0.0, run.states[k, 0], NOMINAL, GAINS, 1.0, 1.0, 0.2, 3.0, 0.1
    )
    assert d_delta == pytest.approx(-m, rel=3e-2)
    assert du2 == 0.0


def test_speed_map_undoes_a_force_deficit():
    # a speed residual r per period asks for the voltage whose force gains r back
    state = np.array([0.0, 0.0, 0.0, 0.8, 0.0, 0.0])
    r = -1e-3
    _, du2 = residual_to_corrections(0.0, r, state, NOMINAL, GAINS, 1.0, 1.0, 0.2, 10.0, 0.1)
    plant = make_plant("kinematic")
    u2 = 7.0  # drive force well inside the adhesion limit at 0.8 m/s
    base = plant.step(state[None], np.array([[0.0, u2]]))[0, dyn.VX]
    boosted = plant.step(state[None], np.array([[0.0, u2 + du2]]))[0, dyn.VX]
    assert boosted - base == pytest.approx(-r, rel=1e-3)


def _steady_rms(run, refs, start=10.0):
    err = np.hypot(run.state("x")[:, 0] - refs[0, :, 0], run.state("y")[:, 0] - refs[0, :, 1])
    return float(np.sqrt(np.mean(err[run.t >= start] ** 2)))


@pytest.mark.parametrize("source", ["oracle", "observer"])
def test_residual_correction_removes_an_injected_steering_offset(source):
    # the estimate is low-passed (3 s by default): judge the steady state after 25 s
    refs = circle_reference(duration=45.0)
    biased = make_plant("kinematic", AsymmetryParams(steer_misalignment_deg=2.0))
    clean = make_plant("kinematic")
    initial = clean.initial_state(1, v_x=0.6)
    e_clean = _steady_rms(run_closed_loop(clean, LAW, initial, refs), refs, 25.0)
    e_biased = _steady_rms(run_closed_loop(biased, LAW, initial, refs), refs, 25.0)
    run = run_closed_loop(biased, LAW, initial, refs, compensation=Compensation(source=source))
    e_fixed = _steady_rms(run, refs, 25.0)
    assert e_biased > 3 * e_clean  # the offset shows
    # the correction takes away (almost) all the error the offset added
    assert e_fixed - e_clean < 0.05 * (e_biased - e_clean)
    # and it does so by settling the servo 2 degrees off the law's demand
    servo = run.state("delta")[2500:-1, 0]
    assert np.mean(servo - run.steer_demand[2500:, 0]) == pytest.approx(
        -math.radians(2.0), rel=0.05
    )


def test_no_correction_on_the_nominal_plant():
    refs = circle_reference(duration=10.0)
    plant = make_plant("kinematic")
    initial = plant.initial_state(1, v_x=0.6)
    plain = run_closed_loop(plant, LAW, initial, refs)
    for source in ("oracle", "observer"):
        run = run_closed_loop(plant, LAW, initial, refs, compensation=Compensation(source=source))
        assert np.abs(run.corrections).max() < 1e-9
        np.testing.assert_allclose(run.states, plain.states, atol=1e-9)


def test_integral_action_removes_a_steady_offset():
    refs = circle_reference()
    biased = make_plant("kinematic", AsymmetryParams(steer_misalignment_deg=2.0))
    initial = biased.initial_state(1, v_x=0.6)
    e_biased = _steady_rms(run_closed_loop(biased, LAW, initial, refs), refs, 20.0)
    # k_i = 0.4 k_p: the integral's own pole near k_i / k_p = 0.4 1/s, well below the
    # position loop's (s^3 + k_d s^2 + k_p s + k_i stable: k_d k_p > k_i)
    ki = 0.4 * ControllerGains().kp
    run = run_closed_loop(
        biased, LAW, initial, refs, compensation=Compensation(integral_gain=ki, integral_limit=1.0)
    )
    assert _steady_rms(run, refs, 20.0) < 0.1 * e_biased


def _random_network(n_in, hidden, relu, seed=0):
    rng = np.random.default_rng(seed)
    widths = [n_in, *hidden, 4]
    layers = [
        (rng.normal(0, 0.5, (widths[i + 1], widths[i])), rng.normal(0, 0.1, widths[i + 1]))
        for i in range(len(widths) - 1)
    ]
    names = FEATURES[:n_in]
    return Network(
        names,
        layers,
        relu,
        rng.normal(0, 1, n_in),
        rng.uniform(0.5, 2, n_in),
        rng.normal(0, 1, 4),
        rng.uniform(0.5, 2, 4),
    ), layers


@pytest.mark.parametrize("relu", [False, True])
def test_compiled_network_matches_torch(relu):
    torch = pytest.importorskip("torch")
    net, layers = _random_network(13, (16, 8), relu)
    mods = []
    for i, (w, b) in enumerate(layers):
        lin = torch.nn.Linear(w.shape[1], w.shape[0]).double()
        with torch.no_grad():
            lin.weight.copy_(torch.tensor(w))
            lin.bias.copy_(torch.tensor(b))
        mods.append(lin)
        if i < len(layers) - 1:
            mods.append(torch.nn.ReLU() if relu else torch.nn.Tanh())
    model = torch.nn.Sequential(*mods)
    x = np.random.default_rng(1).normal(0, 2, (50, 13))
    with torch.no_grad():
        ref = model(torch.tensor((x - net.x_mean) / net.x_std)).numpy() * net.y_std + net.y_mean
    np.testing.assert_allclose(net.predict(x), ref, rtol=1e-12, atol=1e-12)
    buf_a, buf_b = np.empty(net.width), np.empty(net.width)
    for row in range(5):
        buf_a[:13] = (x[row] - net.x_mean) / net.x_std
        out = mlp_forward(net.layer_sizes, net.weights, net.relu, buf_a, buf_b)
        np.testing.assert_allclose(out[:4] * net.y_std + net.y_mean, ref[row], rtol=1e-12)


@pytest.mark.parametrize("tau", [0.0, 0.5])
def test_network_in_the_compiled_loop_equals_a_python_correction_hook(tau):
    """The compiled network path against the generic per-step hook doing the same by hand."""
    names = FEATURE_SETS["extended"]
    rng = np.random.default_rng(3)
    x_mean = np.zeros(len(names))
    x_std = np.ones(len(names))
    x_std[names.index("x_ref")] = x_std[names.index("y_ref")] = 3.0
    # every feature reaches the output (a feature computed wrongly in the loop would show)
    layers = [
        (rng.normal(0, 0.3, (8, len(names))), rng.normal(0, 0.1, 8)),
        (rng.normal(0, 1, (4, 8)), rng.normal(0, 1, 4)),
    ]
    net = Network(
        names, layers, False, x_mean, x_std, np.zeros(4), np.array([1e-4, 1e-4, 2e-4, 1e-4])
    )
    plant = make_plant(
        "kinematic", AsymmetryParams(steer_misalignment_deg=1.0, steer_dead_time=0.03)
    )
    refs = circle_reference(duration=6.0)
    initial = plant.initial_state(1, v_x=0.6)
    comp = Compensation(source="network", filter_time_constant=tau)
    fast = run_closed_loop(plant, LAW, initial, refs, compensation=comp, network=net)
    ids = feature_ids(names)
    applied = np.zeros((refs.shape[1] - 1, 1, 2))
    filtered = np.zeros(4)
    alpha = DT / (tau + DT)
    intended = np.array([np.nan])  # the law's memory, as the compiled loop keeps it

    def hook(k, states, references, commands):
        # the plain law's commands from this twin's own memory (the loop's memory follows
        # its plain commands, the compiled loop's the corrected ones)
        plain_u1, plain_u2, _ = track(states[0], references[0], NOMINAL, GAINS, intended[0])
        feats = np.empty(len(names))
        features_at(
            states[0],
            references[0],
            plain_u1,
            plain_u2,
            applied,
            k,
            0,
            ids,
            NOMINAL,
            False,
            np.zeros((3, 4)),
            feats,
        )
        filtered[:] += alpha * (net.predict(feats[None])[0] - filtered)  # first-order low-pass
        r = filtered
        d_delta, du2 = residual_to_corrections(
            r[2], r[3], states[0], NOMINAL, GAINS, 1.0, 1.0, 0.1, 3.0, 0.1
        )
        corrected = states[0].copy()
        corrected[dyn.DELTA] -= d_delta
        u1, u2, intended[0] = track(corrected, references[0], NOMINAL, GAINS, intended[0])
        u = np.array([u1, u2 + du2])
        u[0] = np.clip(u[0], -NOMINAL[dyn.P_MAX_STEER_CMD], NOMINAL[dyn.P_MAX_STEER_CMD])
        u[1] = np.clip(u[1], 0.0, NOMINAL[dyn.P_MAX_VOLTAGE])
        applied[k, 0] = u
        own[k, 0] = u - [plain_u1, plain_u2]  # the correction against this twin's plain law
        return (u - commands[0])[None]

    own = np.zeros_like(applied)
    slow = run_closed_loop(plant, LAW, initial, refs, correction=hook)
    assert np.abs(fast.corrections).max() > 1e-3
    np.testing.assert_allclose(fast.states, slow.states, atol=1e-10)
    np.testing.assert_allclose(fast.corrections, own, atol=1e-10)


def straight_reference(speed=0.6, duration=30.0, dt=DT):
    """Along +x at constant speed from the origin: (1, K+1, 6)."""
    t = dt * np.arange(int(round(duration / dt)) + 1)
    ref = np.zeros((len(t), 6))
    ref[:, 0], ref[:, 2] = speed * t, speed
    return ref[None]


def test_speed_correction_removes_a_drive_torque_deficit():
    """The speed channel: a weaker right wheel (80% torque) slows the robot; the exact
    residual through the drive map takes away the along-track lag it causes."""
    refs = straight_reference()
    weak = make_plant("kinematic", AsymmetryParams(drive_torque_right=0.8))
    clean = make_plant("kinematic")
    initial = clean.initial_state(1, v_x=0.6)
    e_clean = _steady_rms(run_closed_loop(clean, LAW, initial, refs), refs, 20.0)
    e_weak = _steady_rms(run_closed_loop(weak, LAW, initial, refs), refs, 20.0)
    run = run_closed_loop(weak, LAW, initial, refs, compensation=Compensation(source="oracle"))
    e_fixed = _steady_rms(run, refs, 20.0)
    assert e_weak > 1e-3 and e_weak > 3 * e_clean
    # the map assumes the nominal drive: on this plant a volt gives (1 + 0.8) / 2 = 90% of the
    # nominal force, so cancelling the residual of the law's command leaves about 10% of the
    # deficit (the position loop takes a little more of it)
    assert e_fixed - e_clean < 0.12 * (e_weak - e_clean)
    assert run.corrections[2000:, 0, 1].mean() > 0  # more voltage for the weaker drive


def test_any_malformed_artifact_is_an_artifact_error(tmp_path):
    """Whatever the bytes or the content, loading a residual artifact fails with one
    ArtifactError (the CLI prints it on one line), never with another exception."""
    torch = pytest.importorskip("torch")
    from ackermann.core.training import (
        ARTIFACT_FORMAT,
        ARTIFACT_VERSION,
        ArtifactError,
        load_artifact,
    )

    good = {
        "format": ARTIFACT_FORMAT,
        "version": ARTIFACT_VERSION,
        "activation": "tanh",
        "features": ["x_ref"],
        "state_dict": {},
        "x_mean": torch.zeros(1),
        "x_std": torch.ones(1),
        "y_mean": torch.zeros(4),
        "y_std": torch.ones(4),
    }
    bad_payloads = [
        {**good, "features": 5},
        {**good, "features": ["no_such_feature"]},
        {**good, "x_mean": "abc"},
        {**good, "state_dict": {"0.weight": torch.zeros(3, 7), "0.bias": torch.zeros(2)}},
        {**good, "state_dict": {"0.weight": torch.zeros(4, 1)}},
        {**good, "activation": None},
        [1, 2, 3],
    ]
    rng = np.random.default_rng(0)
    paths = []
    for i, payload in enumerate(bad_payloads):
        path = tmp_path / f"payload{i}.pt"
        torch.save(payload, path)
        paths.append(path)
    saved = paths[0].read_bytes()
    noise = bytes(rng.integers(0, 256, 2000, dtype=np.uint8))
    blobs = [b"", b"PK\x03\x04" + noise[:300], saved[: len(saved) // 2], noise]
    for i, blob in enumerate(blobs):
        path = tmp_path / f"blob{i}.pt"
        path.write_bytes(blob)
        paths.append(path)
    for path in paths:
        with pytest.raises(ArtifactError):
            load_artifact(path)
