"""pillar_group_batch: equal to per-cloud calls, independent of the thread count; safety in forked
DataLoader-like workers and from several Python threads at once."""

from __future__ import annotations

import multiprocessing as mp
import threading

import numpy as np
import pytest

import mojito
from test_lidar import lidar_like_cloud


def clouds(n=6):
    out = [lidar_like_cloud(5000 + 3000 * i, seed=i) for i in range(n)]
    out[2] = out[2].astype(np.float64)      # mixed dtypes
    out[3] = np.zeros((0, 4), np.float32)  # an empty cloud
    return out


def assert_tokens_equal(a, b):
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_batch_equals_per_cloud_calls_for_every_thread_count():
    cs, seeds = clouds(), [11, 12, 13, 14, 15, 2**64 - 1]
    opts = dict(features=("dx", "dy", "z", "c3"), num_pillars=200)
    single = [mojito.pillar_group(c, seed=s, **opts) for c, s in zip(cs, seeds)]
    for threads in (1, 2, 3, 8, None):
        batch = mojito.pillar_group_batch(cs, seeds=seeds, num_threads=threads, **opts)
        assert batch.points.shape == (len(cs), 200, 64, 4) and batch.mask.shape == (len(cs), 200)
        for i, one in enumerate(single):
            assert_tokens_equal([v[i] for v in batch], one)


def test_batch_int_seed_is_reproducible_and_none_is_fresh():
    cs = clouds(4)
    a = mojito.pillar_group_batch(cs, seeds=5, num_threads=1)
    b = mojito.pillar_group_batch(cs, seeds=5, num_threads=2)
    assert_tokens_equal(a, b)
    assert not np.array_equal(a.points[0], a.points[1])
    c, d = mojito.pillar_group_batch(cs), mojito.pillar_group_batch(cs)
    assert not np.array_equal(c.points, d.points)


def test_batch_of_torch_and_of_nothing():
    torch = pytest.importorskip("torch")
    cs = clouds(4)
    t = mojito.pillar_group_batch([torch.from_numpy(c) for c in cs], seeds=[1, 2, 3, 4])
    assert isinstance(t.points, torch.Tensor)
    assert_tokens_equal(t.numpy(), mojito.pillar_group_batch(cs, seeds=[1, 2, 3, 4]))
    empty = mojito.pillar_group_batch([], seeds=[])
    assert empty.points.shape == (0, 512, 64, 3)


def test_batch_bad_input():
    cs = clouds(4)[:2]
    with pytest.raises(ValueError, match="one seed per cloud"):
        mojito.pillar_group_batch(cs, seeds=[1])
    with pytest.raises(ValueError, match=r"clouds\[1\]"):
        mojito.pillar_group_batch([cs[0], np.zeros((5, 2), np.float32)])
    with pytest.raises(TypeError):
        mojito.pillar_group_batch(cs[0][:, :3].copy().reshape(-1))
    with pytest.raises(ValueError, match="num_threads"):
        mojito.pillar_group_batch(cs, num_threads=0)


def _worker(args):
    cloud, seed = args
    return mojito.pillar_group_batch([cloud, cloud], seeds=[seed, seed + 1], num_threads=2).points.sum()


def test_forked_workers_give_the_parent_results():
    """As in a PyTorch DataLoader: the parent has used the kernel (and threads), then forks workers."""
    cs = clouds(4)
    want = [_worker((c, i)) for i, c in enumerate(cs)]
    ctx = mp.get_context("fork")
    with ctx.Pool(2) as pool:
        got = pool.map(_worker, [(c, i) for i, c in enumerate(cs)])
    assert got == want


def test_many_python_threads_at_once():
    cs = clouds(4)
    want = [mojito.pillar_group(c, seed=i) for i, c in enumerate(cs)]
    errors = []

    def run(t):
        try:
            for rep in range(5):
                i = (t + rep) % len(cs)
                got = mojito.pillar_group(cs[i], seed=i) if rep % 2 else \
                    mojito.pillar_group_batch([cs[i]], seeds=[i], num_threads=2)
                assert_tokens_equal([np.asarray(v).reshape(np.shape(w)) for v, w in zip(got, want[i])], want[i])
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=run, args=(t,)) for t in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
