"""The chunk pool an environment's step runs on: every robot once, errors carried back, no
wait for a helper that never joined, and the same numbers on any number of threads."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from ackermann.core.chunks import ChunkPool


@pytest.mark.parametrize(
    ("threads", "chunk", "n"), [(1, 4, 10), (2, 4, 10), (3, 1, 7), (4, 64, 1000)]
)
def test_every_index_is_visited_once(threads, chunk, n):
    pool = ChunkPool(threads, chunk)
    seen = np.zeros(n, dtype=int)
    lock = threading.Lock()

    def visit(i: int, j: int) -> None:
        assert 0 <= i < j <= n
        assert j - i <= chunk or (threads == 1 and (i, j) == (0, n))  # one thread: all at once
        with lock:
            seen[i:j] += 1

    for _ in range(20):
        pool.map(visit, n)
    pool.close()
    assert (seen == 20).all()


def test_an_error_in_a_chunk_reaches_the_caller_and_the_pool_goes_on():
    pool = ChunkPool(2, 1)

    def fail(i: int, j: int) -> None:
        if i == 3:
            raise ValueError("chunk 3")

    with pytest.raises(ValueError, match="chunk 3"):
        pool.map(fail, 8)
    done = []
    pool.map(lambda i, j: done.append(i), 8)
    assert sorted(done) == list(range(8))
    pool.close()
    pool.map(lambda i, j: done.append(-1), 8)  # closed: the caller alone
    assert done[-1] == -1


def test_bad_sizes_are_refused():
    for threads in (0, 65, 1.5, True):
        with pytest.raises(ValueError, match="threads"):
            ChunkPool(threads)
    with pytest.raises(ValueError, match="chunk"):
        ChunkPool(2, 0)


def test_the_env_gives_the_same_numbers_on_one_thread_and_two():
    from ackermann.env import TrackVectorEnv

    runs = []
    for threads in (1, 2):
        env = TrackVectorEnv(40, ["obstacles=shapes", "sensors=typical"], threads=threads, chunk=8)
        obs, infos = env.reset(seed=3)
        total = np.zeros(40)
        for _ in range(60):
            obs, rewards, _, _, infos = env.step(infos["tracker_action"])
            total += rewards
        runs.append((obs, total))
        env.close()
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_an_env_dropped_without_close_ends_its_helpers():
    import gc

    from ackermann.env import TrackVectorEnv

    def helpers() -> int:
        return sum(t.name.startswith("ackermann-chunks") for t in threading.enumerate())

    before = helpers()
    env = TrackVectorEnv(20, ["obstacles=shapes"], threads=2, chunk=8)
    _, infos = env.reset(seed=0)
    env.step(infos["tracker_action"])
    assert helpers() == before + 1
    del env, infos
    gc.collect()
    assert helpers() == before
