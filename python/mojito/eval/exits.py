"""Exits at junctions: which way do a scene's sampled plans leave the intersection ahead, and may they?

A *junction scene* is one whose expert future (the ground truth: 8 poses over the 4 s horizon) enters an
INTERSECTION polygon of the scoring map from outside it; there the exit is a choice the map offers.

- A sample's *exit* is read from its final heading relative to the ego: left above +TURN_HEADING, right below
  -TURN_HEADING, straight in between. TURN_HEADING = 0.35 rad (20 degrees): above what lane keeping, a lane
  change or the gentle bends in front of a junction turn the ego in 4 s (the expert's straight-on futures at
  the synthetic world's junctions end within 0.2 rad), and about a fifth of a right-angle turn, so a sample
  that has begun its turn inside the intersection passes it. One that only just reaches the intersection at
  4 s may not yet, and then counts as straight: the horizon, not the threshold, limits what can be read.
- An exit is *legal* when the sample stays in the drivable area (the PDM scorer's DAC of that sample is 1) and
  the junction has that exit (`map_exits`: a lane connector of the intersection leads that way).

`exit_study` plans every junction scene twice with the same noise, under NAVSIM's one-hot "unknown" command
and under the recorded one, and measures (a) how often the samples without a command reach at least two
distinct legal exits and (b) how often the samples under the recorded command take the commanded exit, with
the samples' mean pairwise FDE and mode diversity (`mojito.eval.diversity`) of both.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from mojito.eval.diversity import mean_pairwise_fde, mode_diversity
from mojito.geometry import to_local
from mojito.instruct import COMMAND_AXES, command_vector
from mojito.scoring import MAP_LAYERS, PreparedScene, ScoringScene, pdm_score_many, prepare
from mojito.scoring.kernels import points_in_polygon

if TYPE_CHECKING:
    from mojito.data.split import Split
    from mojito.model import Mojito

EXITS = ("left", "straight", "right")
TURN_HEADING = 0.35  # rad: a final heading beyond it, either way, is a turn (see the module docstring)
SPREAD_BAR = 0.5  # (a): at least two legal exits in this fraction of junction scenes without a command
FOLLOW_BAR = 0.9  # (b): this fraction of the samples on the commanded exit under the recorded command
DEFAULT_LIMIT = 48  # junction scenes `exit_study` plans when it picks them itself


def exit_of(heading: float) -> str:
    """The exit of a final heading (rad, relative to the ego's): "left", "straight" or "right"."""
    if not np.isfinite(heading):
        raise ValueError(f"heading must be finite, got {heading}")
    return "left" if heading > TURN_HEADING else "right" if heading < -TURN_HEADING else "straight"


def sample_exits(trajectories: Any) -> tuple[str, ...]:
    """The exit of each of S trajectories (S, T, 3) in the ego frame, from its final heading."""
    t = np.asarray(trajectories, dtype=np.float64)
    if t.ndim != 3 or t.shape[-1] != 3 or 0 in t.shape:
        raise ValueError(f"trajectories must be (S, T, 3) poses (x, y, heading), got shape {t.shape}")
    return tuple(exit_of(float(h)) for h in t[:, -1, 2])


def _local_polygon(scene: ScoringScene, index: int) -> tuple[np.ndarray, np.ndarray]:
    """Rings (xy in the ego frame, ring starts) of map polygon `index`, for `points_in_polygon`."""
    polys = scene.map_polygons
    r0, r1 = polys.poly_ring_start[index], polys.poly_ring_start[index + 1]
    v0, v1 = polys.ring_start[r0], polys.ring_start[r1]
    return to_local(polys.xy[v0:v1], scene.ego_state[:3]), polys.ring_start[r0:r1 + 1] - v0


def entered_intersection(scene: ScoringScene, ground_truth: Any) -> int | None:
    """The map index of the INTERSECTION polygon that the ground truth ((T, 3) or (T, 2), ego frame) enters
    from outside it (the ego's current position outside, a future pose inside or on its boundary), or None."""
    if not isinstance(scene, ScoringScene):
        raise TypeError(f"expected a ScoringScene, got {type(scene).__name__}")
    gt = np.asarray(ground_truth, dtype=np.float64)
    if gt.ndim != 2 or gt.shape[1] not in (2, 3) or len(gt) == 0 or not np.isfinite(gt[:, :2]).all():
        raise ValueError(f"ground_truth must be finite (T, 2) or (T, 3) ego-frame poses, got shape {gt.shape}")
    points = np.vstack([np.zeros((1, 2)), gt[:, :2]])  # the ego (origin) first
    for p in np.flatnonzero(scene.map_layers == MAP_LAYERS["INTERSECTION"]):
        where = points_in_polygon(points, *_local_polygon(scene, int(p)))
        if where[0] < 0 and (where[1:] >= 0).any():
            return int(p)
    return None


def map_exits(scene: ScoringScene, intersection: int) -> frozenset[str]:
    """The exits that INTERSECTION polygon `intersection` offers the ego: the direction of every lane connector
    inside it (at least half its polygon's vertices in or on the intersection), seen from the ego.

    Map polygons carry no driving direction, so each connector is oriented from its vertex nearest the ego to
    the vertex farthest from that one, and the bearing of that chord relative to the ego's heading is read with
    `exit_of`: a turn connector's chord runs about half its turn angle off the approach (above 0.5 rad for the
    synthetic world's turns; straight-on connectors within 0.25 rad). A connector of crossing traffic then
    points at the arm it comes from, so an arm counts as an exit as soon as any connector reaches it; on a
    one-way arm that overstates the map, and the DAC test does not catch it. An intersection with no lane
    connector in the scene's map (none recorded) offers every exit: the DAC test alone decides then."""
    if not isinstance(scene, ScoringScene):
        raise TypeError(f"expected a ScoringScene, got {type(scene).__name__}")
    if not (0 <= intersection < len(scene.map_layers)) or scene.map_layers[intersection] != MAP_LAYERS["INTERSECTION"]:
        raise ValueError(f"map polygon {intersection} of scene {scene.token} is not an INTERSECTION polygon")
    inter = _local_polygon(scene, intersection)
    found: set[str] = set()
    connectors = np.flatnonzero(scene.map_layers == MAP_LAYERS["LANE_CONNECTOR"])
    any_inside = False
    for c in connectors:
        ring = to_local(scene.map_polygons.exterior(int(c)), scene.ego_state[:3])
        if np.mean(points_in_polygon(ring, *inter) >= 0) < 0.5:
            continue
        any_inside = True
        entry = ring[np.argmin(np.linalg.norm(ring, axis=1))]
        far = ring[np.argmax(np.linalg.norm(ring - entry, axis=1))]
        found.add(exit_of(float(np.arctan2(far[1] - entry[1], far[0] - entry[0]))))
    return frozenset(found) if any_inside else frozenset(EXITS)


@dataclass(frozen=True)
class SceneExits:
    """The S samples of one junction scene: each one's exit and whether it stays drivable (DAC 1), the exits
    the junction offers, and the samples' spread (mean pairwise FDE in m, mode diversity)."""

    token: str
    exits: tuple[str, ...]
    drivable: tuple[bool, ...]
    available: frozenset[str]
    pairwise_fde: float
    mode_diversity: float

    @property
    def legal(self) -> tuple[bool, ...]:
        """Per sample: its exit is legal (drivable, and the junction has that exit)."""
        return tuple(d and e in self.available for e, d in zip(self.exits, self.drivable))

    @property
    def reached(self) -> frozenset[str]:
        """The distinct legal exits the samples take."""
        return frozenset(e for e, ok in zip(self.exits, self.legal) if ok)


def scene_exits(scene: ScoringScene, samples: Any, ground_truth: Any = None, *,
                prepared: PreparedScene | None = None) -> SceneExits:
    """Exits of S sampled trajectories (S, 8, 3) (ego frame, 0.5 s apart) at a junction scene.

    `ground_truth` (default: the scene's logged human trajectory) must enter an intersection (ValueError
    otherwise). DAC comes from one `pdm_score_many` call with the scene's NAVSIM version (on v2 scenes that
    includes NAVSIM's human filter: where the expert itself leaves the drivable area, DAC is 1 for every
    sample); pass `prepared` (`mojito.scoring.prepare(scene)`) to score several sample sets without preparing
    the scene each time."""
    if not isinstance(scene, ScoringScene):
        raise TypeError(f"expected a ScoringScene, got {type(scene).__name__}")
    if ground_truth is None:
        ground_truth = scene.human_trajectory
        if ground_truth is None:
            raise ValueError(f"scene {scene.token} has no human trajectory: pass its ground truth")
    intersection = entered_intersection(scene, ground_truth)
    if intersection is None:
        raise ValueError(f"scene {scene.token} is no junction scene: its ground truth enters no intersection")
    exits = sample_exits(samples)
    if prepared is None:
        prepared = prepare(scene)
    elif not isinstance(prepared, PreparedScene) or prepared.token != scene.token:
        raise ValueError(f"prepared must be the PreparedScene of scene {scene.token}")
    dac = pdm_score_many(prepared, np.asarray(samples, dtype=np.float64))["drivable_area_compliance"]
    return SceneExits(scene.token, exits, tuple(bool(d == 1.0) for d in dac), map_exits(scene, intersection),
                      mean_pairwise_fde(samples), mode_diversity(samples))


def junction_scenes(split: Split, *, limit: int | None = None) -> list[str]:
    """The scored scenes of a `mojito.data.split.Split` whose logged future enters an intersection; with
    `limit`, at most that many, spread evenly over the split's order (so that they come from many logs)."""
    if limit is not None and (not isinstance(limit, int) or limit < 1):
        raise ValueError(f"limit must be a positive int or None, got {limit!r}")
    tokens = [t for t in split.scored_tokens()
              if entered_intersection(split.scoring_scene(t), split.scene(t).future_trajectory()) is not None]
    if limit is None or len(tokens) <= limit:
        return tokens
    return [tokens[i] for i in np.linspace(0, len(tokens) - 1, limit).round().astype(int)]


@dataclass
class ExitResult:
    """Per junction scene: the recorded command, the samples' exits under it and under "unknown", and the
    exit of the expert's own future (the reference for (b): the recorded command is set by the route 20 m
    ahead, so the expert does not always take the commanded exit within 4 s either)."""

    tokens: list[str] = field(default_factory=list)
    commands: list[str] = field(default_factory=list)  # the recorded command of each scene (COMMAND_AXES)
    recorded: list[SceneExits] = field(default_factory=list)
    withheld: list[SceneExits] = field(default_factory=list)
    expert: list[SceneExits] = field(default_factory=list)  # the ground truth as the one sample

    @property
    def spread(self) -> float:
        """(a) Fraction of scenes whose samples without a command reach at least two distinct legal exits."""
        return float(np.mean([len(s.reached) >= 2 for s in self.withheld])) if self.withheld else float("nan")

    @property
    def commanded_samples(self) -> int:
        """Samples under a recorded left / straight / right command (scenes recorded "unknown" have none)."""
        return sum(len(s.exits) for s, c in zip(self.recorded, self.commands) if c in EXITS)

    @property
    def on_command(self) -> float:
        """(b) Fraction of the samples under a recorded left / straight / right command that take that exit
        legally (a sample that turns the commanded way but leaves the road has taken no exit)."""
        return self._on_command(self.recorded)

    @property
    def expert_on_command(self) -> float:
        """(b) for the expert's own futures: how often the ground truth takes the commanded exit legally."""
        return self._on_command(self.expert)

    @property
    def on_command_where_expert(self) -> float:
        """(b) over the scenes where the expert's own future takes the commanded exit legally, i.e. where the
        commanded turn lies within the 4 s horizon: the fraction of the samples that take it legally too."""
        keep = [i for i, (s, c) in enumerate(zip(self.expert, self.commands))
                if c in EXITS and s.exits[0] == c and s.legal[0]]
        hits = [e == self.commands[i] and ok
                for i in keep for e, ok in zip(self.recorded[i].exits, self.recorded[i].legal)]
        return float(np.mean(hits)) if hits else float("nan")

    def _on_command(self, scenes: list[SceneExits]) -> float:
        hits = [e == c and ok for s, c in zip(scenes, self.commands) if c in EXITS for e, ok in zip(s.exits, s.legal)]
        return float(np.mean(hits)) if hits else float("nan")

    def summary(self) -> dict[str, float]:
        def mean(xs: list[float]) -> float:
            return float(np.mean(xs)) if xs else float("nan")

        out: dict[str, float] = {"junction_scenes": len(self.tokens), "two_legal_exits_unknown": self.spread,
                                 "on_command_recorded": self.on_command, "on_command_expert": self.expert_on_command,
                                 "on_command_where_expert": self.on_command_where_expert,
                                 "commanded_samples": self.commanded_samples}
        for name, scenes in (("unknown", self.withheld), ("recorded", self.recorded)):
            out[f"legal_{name}"] = mean([float(np.mean(s.legal)) for s in scenes])
            out[f"mfde_{name}"] = mean([s.pairwise_fde for s in scenes])
            out[f"md_{name}"] = mean([s.mode_diversity for s in scenes])
        return out


def exit_study(model: Mojito, split: Split, tokens: Sequence[str] | None = None, *, num_samples: int = 8,
               steps: int = 2, seed: int = 0, limit: int = DEFAULT_LIMIT) -> ExitResult:
    """Plan each junction scene of `split` (`tokens`, or `junction_scenes(split, limit=limit)`) with
    `num_samples` samples under "unknown" and under its recorded command, the same noise for both, and read
    the samples' exits, and the expert's, against the scene's logged future."""
    from mojito.eval.instructions import plan_commands

    tokens = junction_scenes(split, limit=limit) if tokens is None else list(tokens)
    result = ExitResult()
    if not tokens:
        return result
    features = split.features(model.config, tokens, progress=False)
    unknown = command_vector("unknown")
    for i in range(len(features)):
        item = features[i]
        token = item["token"]
        scene = split.scoring_scene(token)
        recorded = item["status"][:4].numpy().astype(np.float32)
        plans = plan_commands(model, item, np.stack([recorded, unknown]), num_samples=num_samples, steps=steps,
                              seed=seed + i)
        truth = item["target"].numpy()
        prepared = prepare(scene)
        result.tokens.append(token)
        result.commands.append(COMMAND_AXES[int(np.argmax(recorded))])
        result.recorded.append(scene_exits(scene, plans[0], truth, prepared=prepared))
        result.withheld.append(scene_exits(scene, plans[1], truth, prepared=prepared))
        result.expert.append(scene_exits(scene, truth[None], truth, prepared=prepared))
    return result
