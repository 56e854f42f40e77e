"""Exits at junctions: the heading classifier, the exits a junction's map offers, legality (DAC and the map)
of hand-made trajectories on synthetic junction scenes, and the measures over scenes."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from mojito.eval.exits import (EXITS, TURN_HEADING, ExitResult, SceneExits, entered_intersection, exit_of,
                               map_exits, sample_exits, scene_exits)
from mojito.geometry import to_local
from mojito.scoring import MAP_LAYERS, prepare
from mojito.synth.curves import Curve

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/ (support.py)
from support import junction_log  # noqa: E402


@pytest.fixture(scope="module")
def four_way():
    return junction_log(0)


@pytest.fixture(scope="module")
def three_way():
    return junction_log(8)


def along_lanes(world, scene, exit_name: str) -> np.ndarray:
    """(8, 3) ego-frame poses along the expert's approach lane and the connector from its end toward
    `exit_name`, at the constant speed that ends at the connector's end (where the exit lane begins)."""
    lanes = world.lanes
    approach = lanes[world.info["ego_lanes"][0]]
    heading_in = approach.path.heading[-1]
    turn = {"left": np.pi / 2, "straight": 0.0, "right": -np.pi / 2}[exit_name]
    conn = min((ln for ln in lanes.values() if ln.connector and np.allclose(ln.path.xy[0], approach.path.xy[-1])),
               key=lambda ln: abs(np.angle(np.exp(1j * (ln.path.heading[-1] - heading_in - turn)))))
    path = Curve.from_points(np.concatenate([approach.path.xy[:-1], conn.path.xy]))
    s0 = path.s[np.argmin(np.linalg.norm(path.xy - scene.ego_state[:2], axis=1))]
    s_end = approach.path.length + conn.path.length
    poses = path.pose_at(s0 + (s_end - s0) * np.arange(1, 9) / 8)
    return to_local(poses, scene.ego_state[:3])


def arc(radius: float, length: float) -> np.ndarray:
    """(8, 3) ego-frame poses along a circle from the ego (radius > 0 turns left), `length` m in all."""
    s = length * np.arange(1, 9) / 8
    k = 1.0 / radius
    return np.stack([np.sin(k * s) / k, (1 - np.cos(k * s)) / k, k * s], axis=1)


def test_exits_are_read_from_the_final_heading():
    assert TURN_HEADING == 0.35
    assert [exit_of(h) for h in (0.36, 0.34, 0.0, -0.34, -0.36, 3.0)] == \
        ["left", "straight", "straight", "straight", "right", "left"]
    assert sample_exits(np.stack([arc(20.0, 20.0), arc(-20.0, 20.0), arc(1e6, 30.0)])) == ("left", "right", "straight")
    with pytest.raises(ValueError, match="finite"):
        exit_of(float("nan"))
    with pytest.raises(ValueError, match=r"\(S, T, 3\)"):
        sample_exits(np.zeros((8, 3)))


def test_junction_scenes_are_those_whose_expert_enters_the_intersection(four_way):
    world, scenes = four_way
    assert len(scenes) >= 3
    scene = scenes[0]
    p = entered_intersection(scene, scene.human_trajectory)
    assert p is not None and scene.map_layers[p] == MAP_LAYERS["INTERSECTION"]
    assert entered_intersection(scene, np.zeros((8, 3))) is None  # standing still: never enters
    with pytest.raises(ValueError, match="no junction scene"):
        scene_exits(scene, arc(1e6, 10.0)[None], np.zeros((8, 3)))
    with pytest.raises(ValueError, match="ground_truth"):
        entered_intersection(scene, np.zeros((8, 4)))
    with pytest.raises(TypeError, match="ScoringScene"):
        scene_exits(scene.token, arc(1e6, 10.0)[None])


def test_the_map_offers_the_exits_the_junction_has(four_way, three_way):
    for (world, scenes), expected in ((four_way, set(EXITS)), (three_way, {"straight", "right"})):
        scene = scenes[0]
        assert map_exits(scene, entered_intersection(scene, scene.human_trajectory)) == expected
    lane = int(np.flatnonzero(scenes[0].map_layers == MAP_LAYERS["LANE"])[0])
    with pytest.raises(ValueError, match="not an INTERSECTION"):
        map_exits(scenes[0], lane)


def test_hand_made_turns_are_legal_and_leaving_the_road_is_not(four_way):
    world, scenes = four_way
    scene = scenes[0]  # the ego on the approach, about 30 m before the junction
    turns = {name: along_lanes(world, scene, name) for name in EXITS}
    off_road = arc(8.0, 14.0)  # a sharp left before the junction: across the kerb
    samples = np.stack([turns["left"], turns["straight"], turns["right"], off_road])
    result = scene_exits(scene, samples, prepared=prepare(scene))
    assert result.exits == ("left", "straight", "right", "left")
    assert result.drivable == (True, True, True, False)
    assert result.legal == (True, True, True, False)
    assert result.reached == set(EXITS) and result.available == set(EXITS)
    assert result.pairwise_fde > 10.0 and 0.0 < result.mode_diversity < 1.0
    assert scene_exits(scene, turns["left"][None]).reached == {"left"}  # prepares the scene itself
    with pytest.raises(ValueError, match="PreparedScene of scene"):
        scene_exits(scene, samples, prepared=prepare(scenes[1]))


def test_an_exit_the_junction_lacks_is_not_legal(three_way):
    world, scenes = three_way
    scene = scenes[0]
    samples = np.stack([along_lanes(world, scene, "straight"), along_lanes(world, scene, "right"), arc(25.0, 40.0)])
    result = scene_exits(scene, samples)
    assert result.exits == ("straight", "right", "left")
    assert result.available == {"straight", "right"} and result.drivable[:2] == (True, True)
    assert result.legal == (True, True, False) and result.reached == {"straight", "right"}


def _exits(exits, legal=None) -> SceneExits:
    legal = legal or [True] * len(exits)
    return SceneExits("t", tuple(exits), tuple(legal), frozenset(EXITS), 1.0, 0.5)


def test_the_measures_over_scenes():
    result = ExitResult(tokens=["a", "b", "c"], commands=["left", "straight", "unknown"],
                        recorded=[_exits(["left"] * 3 + ["straight"]),  # 3 of 4 on the command
                                  _exits(["straight", "straight", "left", "straight"], [True, False, True, True]),
                                  _exits(["right"] * 4)],  # recorded "unknown": no command to follow
                        withheld=[_exits(["left", "right", "left", "left"]),  # two exits
                                  _exits(["left", "right", "right", "right"], [False, True, True, True]),  # one
                                  _exits(["straight", "left", "right", "left"])],  # three
                        expert=[_exits(["left"]), _exits(["left"]), _exits(["right"])])
    assert result.spread == pytest.approx(2 / 3)
    assert result.commanded_samples == 8
    assert result.on_command == pytest.approx(5 / 8)  # 3 + 2: the illegal straight does not count
    assert result.expert_on_command == 0.5  # left under left; left under straight
    s = result.summary()
    assert s["junction_scenes"] == 3 and s["two_legal_exits_unknown"] == result.spread
    assert s["on_command_recorded"] == result.on_command and s["legal_unknown"] == pytest.approx(11 / 12)
    assert s["on_command_expert"] == 0.5
    assert result.on_command_where_expert == pytest.approx(3 / 4)  # only scene a: its expert turns left as told
    assert s["on_command_where_expert"] == result.on_command_where_expert
    assert s["mfde_recorded"] == 1.0 and s["md_unknown"] == 0.5
    assert np.isnan(ExitResult().spread) and np.isnan(ExitResult().on_command)
