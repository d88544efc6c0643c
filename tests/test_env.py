"""ackermann/Track-v0: Gymnasium's checker passes, the vector env steps every robot at its own
step, stepping with the tracker's commands gives ``simulate``'s metrics, seeds reproduce,
next-step autoreset, domain randomisation, collisions end episodes, bad arguments are named."""

from __future__ import annotations

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import ackermann.env  # noqa: E402, F401  (registers the environment)
from ackermann.cli.runner import compose  # noqa: E402
from ackermann.conf.assembly import build_simulation  # noqa: E402
from ackermann.core.evaluation import METRICS  # noqa: E402
from ackermann.env import ID, EnvError, TrackVectorEnv  # noqa: E402

SHORT = ["sim.duration=8", "obstacles=none"]


def test_gymnasiums_checker_passes():
    from gymnasium.utils.env_checker import check_env

    env = gymnasium.make(ID, overrides=SHORT)
    check_env(env.unwrapped, skip_render_check=True)


def test_make_vec_gives_the_native_vector_env():
    envs = gymnasium.make_vec(
        ID, num_envs=3, vectorization_mode="vector_entry_point", overrides=SHORT
    )
    assert isinstance(envs.unwrapped, TrackVectorEnv)
    obs, infos = envs.reset(seed=0)
    assert obs.shape == (3, 6 + 2 * 4 + 16) and infos["tracker_action"].shape == (3, 2)
    assert envs.observation_space.contains(obs)
    obs, rewards, terminated, truncated, infos = envs.step(infos["tracker_action"])
    assert obs.shape == (3, 30) and rewards.shape == (3,) and terminated.dtype == bool


@pytest.mark.parametrize("overrides", [[], ["plant=dynamic", "asymmetry=asymmetric"]])
def test_the_trackers_commands_reproduce_simulates_metrics(overrides):
    cfg = ["sim.duration=40", *overrides]
    env = TrackVectorEnv(1, cfg, evaluate=True, home_ends_episode=False)
    obs, infos = env.reset(seed=0)
    while True:
        obs, _, terminated, truncated, infos = env.step(infos["tracker_action"])
        if terminated[0] or truncated[0]:
            break
    got = infos["metrics"][0]
    want = build_simulation(compose("simulate", cfg)).experiment.run().metrics
    for name in METRICS:
        if isinstance(want[name], float):
            assert got[name] == pytest.approx(want[name], rel=1e-9, abs=1e-12, nan_ok=True), name
        else:
            assert got[name] == want[name], name


def test_a_seed_gives_the_same_episodes_and_another_seed_others():
    cfg = [*SHORT, "scenario.initial_offset=0.2", "scenario.initial_heading_offset=0.2"]
    env = TrackVectorEnv(4, cfg)
    first, _ = env.reset(seed=5)
    again, _ = env.reset(seed=5)
    other, _ = env.reset(seed=6)
    assert np.array_equal(first, again)
    assert not np.allclose(first[:, :3], other[:, :3])
    assert len({tuple(row) for row in first[:, :3]}) == 4  # each robot its own start


def test_an_ended_episode_restarts_on_the_next_step():
    env = TrackVectorEnv(2, ["sim.duration=0.5", "obstacles=none"])
    obs, infos = env.reset(seed=1)
    start = obs.copy()
    for _ in range(50):
        obs, rewards, terminated, truncated, infos = env.step(infos["tracker_action"])
    assert truncated.all() and not terminated.any()
    obs, rewards, terminated, truncated, infos = env.step(np.zeros((2, 2)))
    # (the same start: without an initial offset the start is the map's)
    assert np.array_equal(obs[:, :6], start[:, :6])
    assert (rewards == 0).all() and not terminated.any() and not truncated.any()


def test_domain_randomisation_draws_a_robot_per_episode():
    env = TrackVectorEnv(3, SHORT, asymmetry_ranges={"steer_misalignment_deg": [-2, 2]})
    env.reset(seed=0)
    first = env.params.copy()
    assert len({row.tobytes() for row in first}) == 3
    env.reset(seed=1)
    assert not np.array_equal(first, env.params)
    with pytest.raises(EnvError, match="asymmetry_ranges.steer_dead_time: the dead time"):
        TrackVectorEnv(1, SHORT, asymmetry_ranges={"steer_dead_time": [0, 0.05]})
    with pytest.raises(EnvError, match="asymmetry_ranges.steer_gain: unknown key"):
        TrackVectorEnv(1, SHORT, asymmetry_ranges={"steer_gain": [0, 1]})


def test_driving_into_an_obstacle_ends_the_episode_with_the_penalty():
    env = TrackVectorEnv(1, ["obstacles=dense", "sim.duration=60"], reward_collision=10.0)
    env.reset(seed=0)
    high = env.single_action_space.high
    for _ in range(6000):  # full throttle straight ahead, into the course
        obs, rewards, terminated, truncated, _ = env.step(np.array([[0.0, high[1]]]))
        if terminated[0] or truncated[0]:
            break
    assert terminated[0] and not truncated[0]
    assert rewards[0] < -9.0


def test_actions_of_the_wrong_shape_are_named():
    env = TrackVectorEnv(2, SHORT)
    env.reset(seed=0)
    with pytest.raises(EnvError, match=r"actions must be \(2, 2\)"):
        env.step(np.zeros(3))
    with pytest.raises(EnvError, match="actions must be finite"):
        env.step(np.full((2, 2), np.nan))
    assert TrackVectorEnv(np.int64(2), SHORT).num_envs == 2


def test_a_frame_is_an_image_of_the_course():
    env = TrackVectorEnv(2, SHORT, render_mode="rgb_array")
    env.reset(seed=0)
    image = env.render()
    assert image.shape == (480, 640, 3) and image.dtype == np.uint8
    assert image.std() > 10  # not a blank frame


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"num_envs": 0}, r"num_envs must be a whole number in \[1, 100000\]"),
        ({"reward_error": -1.0}, "reward_error must be a finite number >= 0"),
        ({"overrides": ["compensation=observer"]}, "the environment runs the plain loop"),
        ({"overrides": "obstacles=dense"}, "overrides must be a list"),
        ({"render_mode": "human"}, "render_mode must be None or 'rgb_array'"),
        ({"preview": [-1.0]}, "preview must be a list of times in"),
        ({"preview": ["a"]}, "preview must be a list of times in"),
        ({"preview": 5}, "preview must be a list of times in"),
        ({"preview": [1e30]}, "preview must be a list of times in"),
        (
            {"asymmetry_ranges": {"steer_time_constant_left": [0.5, 1.5]}},
            "asymmetry_ranges.steer_time_constant_left: at 1.5",
        ),
        ({"asymmetry_ranges": {"steer_gain_right": [0.5, float("inf")]}}, "give \\[low, high\\]"),
    ],
)
def test_bad_arguments_are_named(kwargs, words):
    kwargs = {"num_envs": 1, "overrides": SHORT, **kwargs}
    with pytest.raises(EnvError, match=words):
        TrackVectorEnv(**kwargs)
