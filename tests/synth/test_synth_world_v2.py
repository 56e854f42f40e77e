"""World v2 (`WorldConfig.v2()`): v1 still writes the same bytes; the expert passes a blocked lane or waits behind
it, and stays a good driver among v2's events."""

from __future__ import annotations

import hashlib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mojito.synth.traffic import EGO_FRONT
from mojito.synth.world import World, WorldConfig, make_world
from mojito.synth.writer import SynthConfig, log_frames, scoring_scenes, synthesize

# The demo's v1 world (busy knobs), written before world v2 existed: the hash of every log, sensor and scoring
# file (not the synth-*.json summary, which lists the configuration and so gains v2's knobs). JPEG and pickle
# bytes depend on the pinned Pillow and numpy. (The files are those of logs pickled with the highest protocol
# and scoring scenes of type ORIGINAL; with protocol 4 and type SYNTHETIC, the earlier format, the hash was
# dadf60bb...e4a6: the world itself is unchanged.)
V1_KNOBS = dict(num_frames=14, p_lead=0.8, p_stalled=0.5, p_crossing=0.7, curvy=0.9)
V1_SHA256 = "b842ab8d0697aae61e62f5a6c1e0520c79e6c2d336a7a0801b4001a22318bbf8"


def _world_hash(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file() and not p.name.startswith("synth-"):
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def test_a_v1_world_writes_the_bytes_it_wrote_before_v2(tmp_path):
    cfg = SynthConfig(logs=1, seed=11, width=64, height=36, workers=1, ground_res=0.5, sensor_frames="all",
                      world=WorldConfig(**V1_KNOBS))  # fmt: skip
    synthesize(tmp_path, cfg, progress=False)
    assert _world_hash(tmp_path) == V1_SHA256


def _block(world: World) -> tuple[float, float]:
    """(start, end) arc length on the route of the standing objects that block the ego's lane."""
    lane_width = world.lanes[world.info["ego_lanes"][0]].width
    s_hits = []
    for tr in world.tracks:
        if tr.kind in ("vehicle", "traffic_cone", "barrier") and not np.any(tr.velocity):
            s, lat = world.route_path.project(tr.pose[0, :2])
            if abs(lat[0]) < lane_width / 2 - 0.2 and s[0] < world.info["stop_s"]:
                s_hits.append(s[0])
    return (min(s_hits), max(s_hits)) if s_hits else (np.nan, np.nan)


@pytest.fixture(scope="module")
def blocked_worlds() -> list[World]:
    """Logs whose lane is blocked ahead of the ego (v2 with a block in every log that has room for one)."""
    cfg = WorldConfig.v2(num_frames=30, events=replace(WorldConfig.v2().events, p_blocked=1.0))
    return [w for w in (make_world(7, i, cfg) for i in range(24)) if np.isfinite(_block(w)[0])]


def test_the_expert_passes_a_blocked_lane_by_a_lane_change_and_returns_before_the_junction(blocked_worlds):
    passed = [w for w in blocked_worlds if w.ego_path is not w.route_path]
    assert passed, "no log where the expert passes the block"
    for w in passed:
        width = w.lanes[w.info["ego_lanes"][0]].width
        _, lat = w.route_path.project(w.ego_path.xy)
        assert abs(np.abs(lat).max() - width) < 0.15, "it drives the centre of the lane beside"
        _, lat_at_line = w.route_path.project(w.ego_path.pose_at(w.info["stop_s"])[:2])
        assert abs(lat_at_line[0]) < 0.05, "back in its lane at the stop line"


def test_the_expert_waits_behind_a_block_it_cannot_pass(blocked_worlds):
    waited = [w for w in blocked_worlds if w.ego_path is w.route_path]
    assert waited, "no log where the expert waits"
    for w in waited:
        lo, _ = _block(w)
        assert np.all(w.ego_s + EGO_FRONT < lo), f"{w.name}: the expert drove into the block"


def test_v2_expert_scores_high_and_never_collides():
    pytest.importorskip("mojito.scoring.api")
    from mojito.scoring import pdm_score

    cfg = SynthConfig(world=WorldConfig.v2(num_frames=16))
    scores = []
    for i in range(12):
        w = make_world(0, i, cfg.world)
        for scene in scoring_scenes(w, log_frames(w, cfg), cfg):
            m = pdm_score(scene, scene.human_trajectory, version="v1")
            assert m["no_at_fault_collisions"] == 1.0 and m["drivable_area_compliance"] == 1.0, w.name
            scores.append(m["score"])
    assert np.mean(scores) >= 0.97

