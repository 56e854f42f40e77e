"""The NAVSIM metric table, the PDMS / EPDMS formula and the one-stage pairing rule of extended comfort.

One place for what callers otherwise repeat: the official column names and the paper's titles of every
sub-metric (`V1_METRICS`, `V2_METRICS` and the column tuples derived from them), the weighted-product score
of one row (`weighted_score`), and which frames NAVSIM's one-stage protocol pairs for two-frame extended
comfort (`one_stage_pairs`). Sources: NAVSIM `navsim/planning/script/run_pdm_score_one_stage.py`
(`infer_start_adjacent_mapping`, `compute_final_scores`) and
`navsim/planning/simulation/planner/pdm_planner/scoring/scene_aggregator.py` at commit 0a380a9; v1.1's
`PDMResults` and `default_scoring_parameters.yaml` for v1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

from mojito import _core

EC_KEY = "two_frame_extended_comfort"


@dataclass(frozen=True)
class Metric:
    """One sub-metric: its official column name, the paper's title, and its part in the score."""

    key: str
    title: str
    weight: float = 0.0  # weight in the weighted average (0: not a term of it)
    multiplier: bool = False  # multiplies the weighted average (NC, DAC and, in v2, DDC, TLC)


# NAVSIM v1.1: PDMS = NC·DAC·(5·EP + 5·TTC + 2·C)/12; DDC is reported with weight 0.
V1_METRICS: tuple[Metric, ...] = (
    Metric("no_at_fault_collisions", "NC", multiplier=True),
    Metric("drivable_area_compliance", "DAC", multiplier=True),
    Metric("ego_progress", "EP", 5.0),
    Metric("time_to_collision_within_bound", "TTC", 5.0),
    Metric("comfort", "Comf.", 2.0),
    Metric("driving_direction_compliance", "DDC"),
)
# NAVSIM v2.2: EPDMS = NC·DAC·DDC·TLC·(5·EP + 5·TTC + 2·LK + 2·HC + 2·EC)/16 (EC only across two frames).
V2_METRICS: tuple[Metric, ...] = (
    Metric("no_at_fault_collisions", "NC", multiplier=True),
    Metric("drivable_area_compliance", "DAC", multiplier=True),
    Metric("driving_direction_compliance", "DDC", multiplier=True),
    Metric("traffic_light_compliance", "TLC", multiplier=True),
    Metric("ego_progress", "EP", 5.0),
    Metric("time_to_collision_within_bound", "TTC", 5.0),
    Metric("lane_keeping", "LK", 2.0),
    Metric("history_comfort", "HC", 2.0),
    Metric(EC_KEY, "EC", 2.0),
)
METRICS = {"v1": V1_METRICS, "v2": V2_METRICS}

# The columns `pdm_score` returns per version (NAVSIM v1.1 `PDMResults`, v2.2 `pdm_score()` rows); v2's
# `pdm_score` is NAVSIM's pre-filter column, `score` the post-filter /14 form.
V1_COLUMNS = (*(m.key for m in V1_METRICS), "score")
V2_COLUMNS = (*(m.key for m in V2_METRICS if m.key != EC_KEY), "multiplicative_metrics_prod", "pdm_score", "score")
EC_COLUMNS = (EC_KEY, "epdms")  # added by pdm_score(previous=...): EC and the /16 score
# The paper's tables, (title, column): v1 Table 1 (NC DAC TTC Comf. EP PDMS), v2 with EC and EPDMS.
_PAPER_ORDER = {
    "v1": ("NC", "DAC", "TTC", "Comf.", "EP"),
    "v2": ("NC", "DAC", "DDC", "TLC", "EP", "TTC", "LK", "HC", "EC"),
}


def result_columns(version: str, *, extended_comfort: bool = False) -> tuple[str, ...]:
    """The per-scene result columns of `version`; with extended_comfort (v2), EC before `score`."""
    if version == "v1":
        return V1_COLUMNS
    if not extended_comfort:
        return V2_COLUMNS
    return (*V2_COLUMNS[:-1], EC_KEY, "score")


def paper_columns(version: str, *, with_ec: bool = True) -> tuple[tuple[str, str], ...]:
    """(title, column) of the paper's table for `version`: v1 ends with ("PDMS", "score"), v2 with
    ("EPDMS", "epdms"); v2 without EC drops EC and ends with ("EPDMS (no EC)", "score")."""
    titles = {m.title: m.key for m in METRICS[version]}
    order = _PAPER_ORDER[version] if version == "v1" or with_ec else _PAPER_ORDER["v2"][:-1]
    last = ("PDMS", "score") if version == "v1" else (("EPDMS", "epdms") if with_ec else ("EPDMS (no EC)", "score"))
    return (*((t, titles[t]) for t in order), last)


def weighted_score(row: Mapping[str, float], version: str) -> float:
    """NAVSIM's per-scene score from a row's (post-filter) sub-metric columns: the product of the
    multipliers times the weighted average of the rest, in NAVSIM's order of operations (weighted sum,
    divided by the total weight, then the product). v2 counts EC when the row holds a finite
    `two_frame_extended_comfort` (/16); without it EC's weight is dropped (/14), as `compute_final_scores`
    does for a frame without a pair."""
    product, total, weights = 1.0, 0.0, 0.0
    for m in METRICS[version]:
        if m.multiplier:
            product *= row[m.key]
        elif m.weight:
            value = row.get(m.key, math.nan) if m.key == EC_KEY else row[m.key]
            if math.isnan(value):
                continue
            total += value * m.weight
            weights += m.weight
    return product * (total / weights)


# ---------------------------------------------------------------------------------------------------------
# one-stage pairing for two-frame extended comfort
# ---------------------------------------------------------------------------------------------------------

MAX_FRAME_GAP_S = 0.55  # infer_start_adjacent_mapping's time_gap_threshold


@dataclass(frozen=True)
class Frame:
    """One scored scene as the pairing reads it: its log, start time and frame type."""

    log_name: str
    timepoint_us: int
    original: bool = True  # SceneFrameType ORIGINAL; synthetic frames are never paired


@dataclass(frozen=True)
class FramePair:
    """Frame `now` (an index into the frames given) and the frame before it in the same log."""

    now: int
    previous: int
    dt_s: float  # start time of now minus that of previous, s, as NAVSIM computes it
    reason: str = ""  # why extended comfort cannot be computed for this pair ("": it can)


def frame_gap_s(previous_us: int, now_us: int) -> float:
    """The frame gap NAVSIM uses: the difference of the two TimePoint.time_s (µs · 1e-6) values."""
    return int(now_us) * 1e-6 - int(previous_us) * 1e-6


def frame_gap_reason(dt_s: float) -> str:
    """Why two frames dt_s apart cannot be compared for extended comfort ("" if they can). The rule is the
    C++ scorer's (`_core.extended_comfort_shift`): NAVSIM's scene aggregator asserts 0 < Δt < 0.55 s and
    drops round(Δt / 0.1) samples, so Δt must also round to at least one 0.1 s sample."""
    if _core.extended_comfort_shift(dt_s) > 0:
        return ""
    return (f"extended comfort: frames {dt_s:.6f} s apart cannot be compared (NAVSIM's scene aggregator needs "
            "0 < dt < 0.55 s and round(dt / 0.1) >= 1)")  # fmt: skip


def one_stage_pairs(frames: Sequence[Frame]) -> list[FramePair]:
    """NAVSIM's one-stage pairing (`infer_start_adjacent_mapping`): the ORIGINAL frames of each log, sorted
    by start time; each frame is paired with the one before it when |Δt| <= 0.55 s. Pass the frames that
    were scored (NAVSIM pairs the valid rows only). EC goes to the later frame only.

    Where NAVSIM would then fail its assertion 0 < Δt < 0.55 s (equal start times, a gap of exactly
    0.55 s) the pair is kept with a `reason` and no EC, instead of ending the run. Deliberate difference:
    frames without a log name are never paired (NAVSIM's caches always name their log)."""
    by_log: dict[str, list[int]] = {}
    for i, f in enumerate(frames):
        if f.original and f.log_name:
            by_log.setdefault(f.log_name, []).append(i)
    pairs: list[FramePair] = []
    for indices in by_log.values():
        indices.sort(key=lambda i: int(frames[i].timepoint_us))  # stable: equal times keep their order
        for prev, now in zip(indices, indices[1:]):
            dt = frame_gap_s(frames[prev].timepoint_us, frames[now].timepoint_us)
            if abs(dt) <= MAX_FRAME_GAP_S:
                pairs.append(FramePair(now, prev, dt, frame_gap_reason(dt)))
    return pairs
