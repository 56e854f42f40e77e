"""Property tests of the data kernels against independent references: bilinear resize vs torch, ray-box vs
ray marching, curvature integration vs circles, convex hull vs containment."""

from __future__ import annotations

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from mojito.data.features import resize_bilinear
from mojito.synth.curves import Curve, convex_hull, integrate_curvature
from mojito.synth.lidar_scan import ray_box


@settings(max_examples=60, deadline=None)
@given(
    h=st.integers(1, 40), w=st.integers(1, 40), oh=st.integers(1, 40), ow=st.integers(1, 40), seed=st.integers(0, 10**6)
)
def test_resize_matches_torch_bilinear_half_pixel(h, w, oh, ow, seed):
    img = np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)
    ours = resize_bilinear(img, oh, ow).astype(int)
    t = torch.from_numpy(img).permute(2, 0, 1)[None].double()
    ref = torch.nn.functional.interpolate(t, size=(oh, ow), mode="bilinear", align_corners=False, antialias=False)
    exact = ref[0].permute(1, 2, 0).numpy()
    differ = ours != np.floor(exact + 0.5)
    # Only exact .5 ties may round either way (float32 arithmetic here, float64 in the reference).
    assert np.all(np.abs(exact[differ] % 1.0 - 0.5) < 1e-4)
    assert np.abs(ours - exact).max() <= 0.5 + 1e-4


@settings(max_examples=200, deadline=None)
@given(
    center=st.tuples(*[st.floats(-5, 5)] * 3),
    half=st.tuples(*[st.floats(0.2, 3.0)] * 3),
    yaw=st.floats(-np.pi, np.pi),
    origin=st.tuples(*[st.floats(-12, 12)] * 3),
    direction=st.tuples(*[st.floats(-1, 1)] * 3),
)
def test_ray_box_entry_matches_ray_marching(center, half, yaw, origin, direction):
    d = np.array(direction)
    if np.linalg.norm(d) < 1e-3:
        return
    d /= np.linalg.norm(d)
    c, hf, o = np.array(center), np.array(half), np.array(origin)
    rot = np.array([[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]])  # world -> box frame

    def inside(p, margin=0.0):
        q = p - c
        local = np.concatenate([q[..., :2] @ rot.T, q[..., 2:]], axis=-1)
        return np.all(np.abs(local) <= hf - margin, axis=-1)

    if inside(o):
        return  # rays that start inside are misses by definition
    t, _ = ray_box(o, d[None], c, yaw, hf)
    ts = np.linspace(0.0, 40.0, 40001)
    hits = inside(o + ts[:, None] * d, margin=1e-6)  # the open box: rays sliding along a face are grazing
    if hits.any():  # the entry point is on the surface, and no earlier sample is inside
        assert np.isfinite(t[0])
        q = o + t[0] * d - c
        local = np.abs(np.concatenate([q[:2] @ rot.T, q[2:]]))
        assert np.all(local <= hf + 1e-6) and np.any(np.isclose(local, hf, atol=1e-6))
        assert not hits[ts < t[0] - 1e-9].any()
    elif np.isfinite(t[0]) and t[0] < 40.0:  # a grazing hit, thinner than the marching step
        q = o + t[0] * d - c
        local = np.abs(np.concatenate([q[:2] @ rot.T, q[2:]]))
        assert np.all(local <= hf + 1e-6) and np.any(np.isclose(local, hf, atol=1e-6))


@settings(max_examples=50, deadline=None)
@given(radius=st.floats(10.0, 300.0), sign=st.sampled_from([-1.0, 1.0]), length=st.floats(5.0, 60.0))
def test_constant_curvature_integrates_to_a_circle(radius, sign, length):
    ds = 0.05
    pts = integrate_curvature(np.full(int(length / ds), sign / radius), ds)
    centre = np.array([0.0, sign * radius])  # the left (or right) normal of the start pose
    np.testing.assert_allclose(np.linalg.norm(pts - centre, axis=1), radius, rtol=1e-5)
    path = Curve.from_points(pts, spacing=0.5)
    np.testing.assert_allclose(path.curvature[2:-2], sign / radius, rtol=0.02, atol=1e-4)


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(3, 60))
def test_convex_hull_contains_every_point_and_is_convex(seed, n):
    pts = np.random.default_rng(seed).normal(size=(n, 2)) * 10
    hull = convex_hull(pts)
    edges = np.roll(hull, -1, axis=0) - hull
    to_pts = pts[None, :, :] - hull[:, None, :]
    cross = edges[:, None, 0] * to_pts[..., 1] - edges[:, None, 1] * to_pts[..., 0]
    assert np.all(cross >= -1e-7), "every point on the left of every counter-clockwise edge"
    assert all(np.any(np.all(np.isclose(pts, v), axis=1)) for v in hull), "hull vertices are input points"
