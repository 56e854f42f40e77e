"""BEV semantic targets (mojito.data.bev) and the planner's auxiliary BEV loss.

The rasters are checked against an independent reference (matplotlib's point-in-path, numpy box tests) on
official NAVSIM metric caches, whose maps are real nuPlan maps; the loss and the mirror on example batches.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.path import Path as MplPath

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/ (support.py)

from mojito.data import BEV_CHANNELS, BevConfig, WithBev, bev_target, bev_targets  # noqa: E402
from mojito.model import Mojito, MojitoConfig, example_batch  # noqa: E402
from mojito.model.batch import mirror_scenes  # noqa: E402
from mojito.scoring import load_metric_cache  # noqa: E402
from mojito.scoring.scene import OBJECT_TYPES  # noqa: E402

CH = {name: i for i, name in enumerate(BEV_CHANNELS)}


@pytest.fixture(scope="module")
def vectors(shared) -> Path:
    return shared / "navsim_vectors"


@pytest.fixture(scope="module")
def scenes(vectors) -> dict:
    cases = json.loads((vectors / "cases.json").read_text())
    return {(c["id"], v): load_metric_cache(vectors / c["files"][v]) for c in cases[:6] for v in ("v1", "v2")}


def _world_cells(scene, cfg: BevConfig) -> tuple[np.ndarray, np.ndarray]:
    """Cell centres in the ego frame and in the global frame, by explicit rotation (the reference)."""
    x, y, yaw = scene.ego_state[:3]
    (x0, x1), (y0, y1), (h, w) = cfg.x_range, cfg.y_range, cfg.grid
    local = np.array([(x0 + (r + 0.5) * (x1 - x0) / h, y0 + (c + 0.5) * (y1 - y0) / w)
                      for r in range(h) for c in range(w)])
    rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    return local, local @ rot.T + (x, y)


def _in_polygons(points: np.ndarray, polys, which) -> np.ndarray:
    """matplotlib reference: in the exterior and in none of the holes of any polygon in `which`."""
    hit = np.zeros(len(points), bool)
    for p in which:
        rings = [polys.xy[polys.ring_start[r]:polys.ring_start[r + 1]]
                 for r in range(polys.poly_ring_start[p], polys.poly_ring_start[p + 1])]
        inside = MplPath(rings[0]).contains_points(points)
        for hole in rings[1:]:
            inside &= ~MplPath(hole).contains_points(points)
        hit |= inside
    return hit


def test_rasters_match_an_independent_reference_on_navsim_caches(scenes) -> None:
    cfg = BevConfig()
    for key, scene in scenes.items():
        bev = bev_target(scene, cfg)
        assert bev.shape == (len(BEV_CHANNELS), 32, 32) and bev.dtype == np.uint8 and set(np.unique(bev)) <= {0, 1}
        _, world = _world_cells(scene, cfg)
        drivable = _in_polygons(world, scene.map_polygons, range(len(scene.map_polygons)))
        # cells whose centre sits on a polygon edge may differ; there are none in practice
        assert (bev[CH["drivable"]].ravel() != drivable).sum() <= 2, key
        assert drivable.mean() > 0.05, key  # the ego stands on the road
        seg = scene.centerline[:, :2]
        a, b = seg[:-1], seg[1:]
        ab = b - a
        u = np.clip(((world[:, None] - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0, 1)
        dist = np.linalg.norm(world[:, None] - (a + u[..., None] * ab), axis=-1).min(axis=1)
        np.testing.assert_array_equal(bev[CH["route"]].ravel(), dist <= cfg.route_halfwidth, err_msg=str(key))
        now = scene.box_step == 0
        kinds = scene.track_types[scene.box_track[now]]
        ego_rot = np.array([[np.cos(scene.ego_state[2]), -np.sin(scene.ego_state[2])],
                            [np.sin(scene.ego_state[2]), np.cos(scene.ego_state[2])]])
        for channel, types in (("vehicle", ["VEHICLE"]), ("vulnerable", ["PEDESTRIAN", "BICYCLE"]),
                               ("static", ["TRAFFIC_CONE", "BARRIER", "CZONE_SIGN", "GENERIC_OBJECT"])):
            ref = np.zeros(len(world), bool)
            sel = np.isin(kinds, [OBJECT_TYPES[k] for k in types])
            for pose, size in zip(scene.box_pose[now][sel], scene.box_size[now][sel]):
                d = world - pose[:2]
                c, s = np.cos(pose[2]), np.sin(pose[2])
                ref |= (np.abs(d @ [c, s]) <= size[0] / 2) & (np.abs(d @ [-s, c]) <= size[1] / 2)
                centre = (pose[:2] - scene.ego_state[:2]) @ ego_rot  # and the cell the box centre stands in
                r, col = (int(np.floor((centre[i] - lo) / 2.0)) for i, lo in ((0, cfg.x_range[0]), (1, cfg.y_range[0])))
                if 0 <= r < 32 and 0 <= col < 32:
                    ref[r * 32 + col] = True
            np.testing.assert_array_equal(bev[CH[channel]].ravel(), ref, err_msg=f"{key} {channel}")
        red = np.flatnonzero(scene.red_light_step == 0)
        ref = _in_polygons(world, scene.red_light_polygons, red)
        np.testing.assert_array_equal(bev[CH["red_light"]].ravel(), ref, err_msg=str(key))
    assert any(bev_target(s)[CH["vehicle"]].any() for s in scenes.values())


def test_raster_axes_follow_the_ego_frame() -> None:
    """A box 20 m ahead and 10 m left of an ego heading north lands at row (20+8)/2, column (10+32)/2."""
    from mojito.scoring.scene import PolygonSet, ScoringScene, box_corners

    yaw, ego = np.pi / 2, np.array([100.0, 50.0])
    ahead_left = ego + np.array([-10.0, 20.0])  # heading north: forward is +y, left is -x
    pose = np.array([[*ahead_left, yaw]])
    size = np.array([[0.6, 0.6]])
    road = PolygonSet.from_list([np.array([[90.0, 40.0], [110.0, 40.0], [110.0, 120.0], [90.0, 120.0]])])
    state = np.zeros(11)
    state[:3] = (*ego, yaw)
    scene = ScoringScene(
        token="t", log_name="", timepoint_us=0, version="v1", scene_type=0, ego_state=state,
        pdm_states=np.tile(state, (51, 1)), pdm_times_us=np.arange(51, dtype=np.int64) * 100_000,
        track_tokens=["p"], track_types=np.array([OBJECT_TYPES["PEDESTRIAN"]], np.int8),
        track_is_agent=np.array([True]), track_velocity=np.zeros((1, 2)), box_step=np.zeros(1, np.int32),
        box_track=np.zeros(1, np.int32), box_pose=pose, box_size=size, box_velocity=np.zeros((1, 2)),
        box_corners=box_corners(pose, size), num_steps=51, map_polygons=road,
        map_layers=np.zeros(1, np.int8), map_ids=["road"], route_lane_ids=["road"],
        centerline=np.array([[100.0, 40.0, yaw], [100.0, 120.0, yaw]]))
    bev = bev_target(scene)
    assert np.argwhere(bev[CH["vulnerable"]]).tolist() == [[14, 21]]  # smaller than a cell: its own cell
    assert bev[CH["route"], :, 15:17].all() and not bev[CH["route"], :, :15].any()  # along x, on y = 0
    # the road spans x in [-10, 70] ahead and y in [-10, 10] of the ego: rows from 0, columns 11..20
    assert bev[CH["drivable"], :, 11:21].all() and not bev[CH["drivable"], :, :11].any()
    assert not bev[CH["drivable"], :, 21:].any()


def test_bev_config_rejects_bad_grids() -> None:
    with pytest.raises(ValueError, match="symmetric"):
        BevConfig(y_range=(-10.0, 20.0))
    with pytest.raises(ValueError, match="empty grid"):
        BevConfig(x_range=(5.0, 5.0))


def test_scenes_without_a_scoring_scene_are_ignored() -> None:
    out = bev_targets(["a", "b"], lambda t: None, progress=False)
    assert (out["a"] == 255).all() and out["a"].shape == (6, 32, 32)

    class Base(torch.utils.data.Dataset):
        tokens = ["a", "c"]

    with pytest.raises(ValueError, match="no BEV raster"):
        WithBev(Base(), out)


# ---------------------------------------------------------------------------------------------------------
# the auxiliary loss


def _bev_batch(cfg: MojitoConfig, B: int = 4, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    batch = example_batch(cfg, B, g)
    batch["bev"] = (torch.rand(B, cfg.bev_channels, *cfg.bev_grid, generator=g) < 0.3).to(torch.uint8)
    return batch


def test_bev_loss_reaches_the_sensor_streams_and_skips_ignored_scenes() -> None:
    torch.manual_seed(0)
    cfg = MojitoConfig.preset("tiny", bev_weight=3.0)
    model = Mojito(cfg).eval()
    batch = _bev_batch(cfg)
    gen = lambda: torch.Generator().manual_seed(1)  # noqa: E731
    out = model.loss(batch, gen())
    plain = Mojito(MojitoConfig.preset("tiny")).eval()
    plain.load_state_dict({k: v for k, v in model.state_dict().items() if not k.startswith("bev_head")})
    base = plain.loss(batch, gen())
    torch.testing.assert_close(out["loss"], base["loss"] + 3.0 * out["bev"])
    assert 0.3 < float(out["bev"]) < 2.0
    out["loss"].backward()
    assert model.patch_embed.proj.weight.grad.abs().sum() > 0 and model.bev_head.queries.grad.abs().sum() > 0
    # scene 1 IGNORE: the loss is the mean BCE of the other three scenes' logits
    logits = []
    hook = model.bev_head.register_forward_hook(lambda mod, args, res: logits.append(res.detach()))
    ignored = dict(batch, bev=batch["bev"].clone())
    ignored["bev"][1] = 255
    got = model.loss(ignored, gen())["bev"]
    keep = [0, 2, 3]
    expect = torch.nn.functional.binary_cross_entropy_with_logits(logits[0][keep], batch["bev"][keep].float())
    torch.testing.assert_close(got, expect)
    ignored["bev"][:] = 255
    assert float(model.loss(ignored, gen())["bev"]) == 0.0
    hook.remove()


def test_bev_batches_are_checked_and_ignored_without_a_head() -> None:
    cfg = MojitoConfig.preset("tiny", bev_weight=1.0)
    model = Mojito(cfg)
    batch = _bev_batch(cfg)
    with pytest.raises(TypeError, match="uint8"):
        model.loss(dict(batch, bev=batch["bev"].float()))
    with pytest.raises(ValueError, match=r"batch\['bev'\] has shape"):
        model.loss(dict(batch, bev=batch["bev"][:, :, :16]))
    plain = Mojito(MojitoConfig.preset("tiny"))
    assert not hasattr(plain, "bev_head") and "bev" not in plain.loss(batch)
    with pytest.raises(ValueError, match="bev_grid"):
        MojitoConfig.preset("tiny", bev_grid=(30, 32))
    with pytest.raises(ValueError, match="bev_weight"):
        MojitoConfig.preset("tiny", bev_weight=-1.0)


@settings(max_examples=20, deadline=None)
@given(st.lists(st.booleans(), min_size=3, max_size=3))
def test_mirroring_flips_the_raster_columns(which) -> None:
    cfg = MojitoConfig.preset("tiny", bev_weight=1.0)
    batch = _bev_batch(cfg, B=3)
    w = torch.tensor(which)
    once = mirror_scenes(batch, w)
    for i, m in enumerate(which):
        expect = batch["bev"][i].flip(-1) if m else batch["bev"][i]
        assert torch.equal(once["bev"][i], expect)
    assert torch.equal(mirror_scenes(once, w)["bev"], batch["bev"])


def test_mirrored_raster_is_the_raster_of_the_mirrored_scene(scenes) -> None:
    """Mirroring the scene itself (y -> -y in the ego frame) gives the column-flipped raster."""
    import dataclasses

    from mojito.scoring.scene import PolygonSet, box_corners

    scene = scenes[next(iter(scenes))]
    x, y, yaw = scene.ego_state[:3]
    rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])

    def mirror(xy: np.ndarray) -> np.ndarray:  # global -> ego, y -> -y, -> global
        local = (xy - (x, y)) @ rot
        return (local * (1, -1)) @ rot.T + (x, y)

    def mirror_heading(h: np.ndarray) -> np.ndarray:
        return 2 * yaw - h

    polys = scene.map_polygons
    m_polys = PolygonSet(mirror(polys.xy), polys.ring_start, polys.poly_ring_start)
    pose = np.concatenate([mirror(scene.box_pose[:, :2]), mirror_heading(scene.box_pose[:, 2:])], axis=1)
    red = scene.red_light_polygons
    mirrored = dataclasses.replace(
        scene, map_polygons=m_polys, box_pose=pose, box_corners=box_corners(pose, scene.box_size),
        centerline=np.concatenate([mirror(scene.centerline[:, :2]), mirror_heading(scene.centerline[:, 2:])], 1),
        red_light_polygons=PolygonSet(mirror(red.xy), red.ring_start, red.poly_ring_start))
    a, b = bev_target(scene), bev_target(mirrored)
    assert (a[:, :, ::-1] != b).sum() <= 4  # cells whose centre lies exactly on an edge may differ
