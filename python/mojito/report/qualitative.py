"""Figures of the paper's qualitative claims, and the demo report's section that shows them.

- `plot_instructions`: one scene planned under several instructions (paper Fig. "language" (a): left blue,
  straight green, right red).
- `plot_samples`: S diffusion samples per scene, with their diversity (mean pairwise FDE, mode diversity);
  the report draws junction scenes under the recorded command and again with it withheld ("unknown"), and
  measures the exits the samples take (`mojito.eval.exits`).
- `plot_fan`: the continuous-instruction fan, the command interpolated from left to straight (Fig. (b)).
- `attention_maps` / `plot_attention`: the action-to-image attention of each Modal Joint Attention block,
  averaged over heads and the 8 waypoint queries (and over the solver's network evaluations), drawn over the
  stitched camera image (paper Fig. "attn_cr").

BEV panels reuse the demo's `mojito.report.figures.plot_bev` for the scene and draw plans in the same frame: ego x
forward (up), y left (left).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import torch

from mojito.eval.diversity import mean_pairwise_fde, mode_diversity
from mojito.report.figures import plot_bev

COMMAND_COLORS = {"left": "#1f77b4", "straight": "#2ca02c", "right": "#d62728"}  # the paper's figure (a)


def _uv(traj: np.ndarray) -> np.ndarray:
    """Ego (x, y) of a plan, from the origin, to plot (u, v) = (-y, x)."""
    pts = np.vstack([[0.0, 0.0], np.asarray(traj, dtype=np.float64)[:, :2]])
    return np.stack([-pts[:, 1], pts[:, 0]], axis=1)


def _extent(plans: np.ndarray, margin: float = 8.0) -> tuple[float, float, float, float]:
    """A BEV window (y_min, y_max, x_min, x_max) around all plans, at least the demo's 40 x 56 m."""
    xy = np.asarray(plans, dtype=np.float64).reshape(-1, np.shape(plans)[-1])[:, :2]
    half = max(20.0, np.abs(xy[:, 1]).max() + margin)
    return (-half, half, min(-8.0, xy[:, 0].min() - margin), max(48.0, xy[:, 0].max() + margin))


def _background(ax: plt.Axes, scene: Any, plans: np.ndarray, title: str, pillars: np.ndarray | None = None) -> None:
    plot_bev(ax, scene, {}, pillars=pillars, title=title, extent=_extent(plans))


def _color_of(name: str, index: int) -> str:
    for key, color in COMMAND_COLORS.items():
        if key in name.lower() and not ("slight" in name.lower() and key != "straight"):
            return color
    return f"C{(index + 3) % 10}"


def _save(fig: plt.Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def plot_instructions(scene: Any, plans: Mapping[str, np.ndarray], path: str | Path, *, title: str = "",
                      ground_truth: np.ndarray | None = None) -> Path:
    """One BEV panel: each instruction's samples ((S, 8, 3) or (8, 3)) in its own colour."""
    arrays = {k: np.asarray(v).reshape(-1, *np.shape(v)[-2:]) for k, v in plans.items()}
    fig, ax = plt.subplots(figsize=(4.6, 5.6))
    _background(ax, scene, np.concatenate(list(arrays.values())), title)
    for i, (name, samples) in enumerate(arrays.items()):
        color = _color_of(name, i)
        for j, traj in enumerate(samples):
            uv = _uv(traj)
            ax.plot(uv[:, 0], uv[:, 1], color=color, lw=1.8, marker="o", ms=2.5, alpha=0.9 if j == 0 else 0.5,
                    label=name if j == 0 else None, zorder=5)
    if ground_truth is not None:
        uv = _uv(ground_truth)
        ax.plot(uv[:, 0], uv[:, 1], color="k", lw=1.2, ls=":", label="recorded (expert)", zorder=4.5)
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, -0.02 - 0.05 * len(arrays)), fontsize=7, frameon=False)
    fig.tight_layout()
    return _save(fig, path)


def plot_samples(items: Sequence[Mapping[str, Any]], path: str | Path, cols: int = 3) -> Path:
    """A grid of BEV panels, each with one scene's S samples (keys: scene, samples (S, 8, 3), title)."""
    rows = (len(items) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 4.5 * rows), squeeze=False)
    for ax, item in zip(axes.ravel(), items):
        samples = np.asarray(item["samples"])
        head = f"{item.get('title', '')}\nS={len(samples)}  mFDE {mean_pairwise_fde(samples):.2f} m  " \
               f"MD {mode_diversity(samples):.2f}"
        _background(ax, item["scene"], samples, head)
        for j, traj in enumerate(samples):
            uv = _uv(traj)
            ax.plot(uv[:, 0], uv[:, 1], color=plt.cm.plasma(j / max(1, len(samples) - 1) * 0.85), lw=1.3,
                    alpha=0.8, zorder=5)
    for ax in axes.ravel()[len(items):]:
        ax.axis("off")
    fig.tight_layout()
    return _save(fig, path)


def plot_fan(scene: Any, weights: np.ndarray, plans: np.ndarray, path: str | Path, *, title: str = "",
             start: str = "left", end: str = "straight") -> Path:
    """Plans (n, S, 8, 3) under commands blended from `start` (weight 0) to `end` (weight 1), coloured by weight."""
    plans = np.asarray(plans).reshape(len(weights), -1, *np.shape(plans)[-2:])
    fig, ax = plt.subplots(figsize=(4.8, 5.6))
    _background(ax, scene, plans, title)
    cmap = plt.cm.coolwarm
    for w, samples in zip(weights, plans):
        for traj in samples:
            uv = _uv(traj)
            ax.plot(uv[:, 0], uv[:, 1], color=cmap(float(w)), lw=1.6, marker="o", ms=2, alpha=0.85, zorder=5)
    bar = fig.colorbar(plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, 1)), ax=ax, fraction=0.04, pad=0.02)
    bar.set_label(f"command: {start} (0) → {end} (1)", fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


# --- attention --------------------------------------------------------------------------------------------

@torch.no_grad()
def attention_maps(model, batch: dict[str, torch.Tensor], *, steps: int = 2, seed: int = 0) -> np.ndarray:
    """Action-to-image attention (B, depth, rows, cols) of one plan per scene: the softmax weight (over all
    keys) that falls on each image patch, averaged over heads, waypoint queries and the solver's evaluations.

    Plans through the uncached joint pass (sensor queries in cross mode see the same keys as under the cache,
    so the plan is the same) with the model's `record_attention` hook on; the hook is off again afterwards.
    """
    with model.record_attention() as records:
        model.plan(batch, steps=steps, generator=torch.Generator().manual_seed(seed), cache_sensors=False)
    return torch.stack(records).mean(0).cpu().numpy()  # (evaluations, B, depth, r, c) -> (B, depth, r, c)


def _upsample(m: np.ndarray, height: int, width: int) -> np.ndarray:
    """Nearest-patch upsampling of a (rows, cols) map to an image's size (patches stay visible)."""
    r = (np.arange(height) * m.shape[0] // height)
    c = (np.arange(width) * m.shape[1] // width)
    return m[r][:, c]


def plot_attention(image: np.ndarray, maps: np.ndarray, path: str | Path, *, blocks: Sequence[int] | None = None,
                   title: str = "") -> Path:
    """Each chosen block's map (depth, rows, cols) over the stitched camera image ((H, W, 3) uint8 or
    (3, H, W) float in [0, 1]), one row per block, normalised per block to its own maximum."""
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[0] == 3 and img.shape[-1] != 3:
        img = img.transpose(1, 2, 0)
    img = img.astype(np.float64) / (255.0 if img.dtype == np.uint8 or img.max() > 1.5 else 1.0)
    maps = np.asarray(maps)
    blocks = list(range(len(maps))) if blocks is None else list(blocks)
    bad = [b for b in blocks if not 0 <= b < len(maps)]
    if bad:
        raise ValueError(f"blocks {bad} out of range: the model has {len(maps)} blocks (0..{len(maps) - 1})")
    h, w = img.shape[:2]
    fig, axes = plt.subplots(len(blocks), 1, figsize=(10, 10 * h / w * len(blocks) + 0.6), squeeze=False)
    for ax, b in zip(axes[:, 0], blocks):
        m = maps[b] / max(float(maps[b].max()), 1e-12)
        ax.imshow(img, interpolation="bilinear")
        ax.imshow(_upsample(m, h, w), cmap="jet", alpha=0.45, vmin=0, vmax=1, interpolation="bilinear")
        ax.set_title(f"block {b + 1} of {len(maps)}: action → image attention "
                     f"(image share {100 * float(maps[b].sum()):.0f} % of the weight)", fontsize=8)
        ax.axis("off")
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def stitched_camera(split, token: str) -> np.ndarray:
    """The full-resolution cropped [L0 | F0 | R0] panorama of a scene (what the model's image is resized from)."""
    from mojito.data.features import stitch_cameras

    scene = split.loader[token]
    return stitch_cameras(scene.camera("CAM_L0"), scene.camera("CAM_F0"), scene.camera("CAM_R0"))


def samples_figure(model, split, feats, path: str | Path, *, num_samples: int = 8, steps: int = 2,
                   seed: int = 0, command: str | None = None) -> Path:
    """`plot_samples` of every scene of `feats` (a features dataset of `split`), sampled under its own recorded
    command or, with `command` (a `mojito.instruct` vocabulary name such as "unknown"), under that one; scene i
    draws its noise from seed + i either way, so two figures of the same scenes differ only in the command."""
    from mojito.data.dataset import collate
    from mojito.eval.instructions import with_commands
    from mojito.instruct import command_vector

    vector = None if command is None else command_vector(command)[None]
    items = []
    for i in range(len(feats)):
        item = feats[i]
        batch = collate([item]) if vector is None else with_commands(item, vector)
        g = torch.Generator().manual_seed(seed + i)
        samples = model.plan(batch, num_samples=num_samples, steps=steps, generator=g)[0].double().numpy()
        title = f"{item['token'][:12]} · {command or 'recorded command'}"
        items.append({"scene": split.scoring_scene(item["token"]), "samples": samples, "title": title})
    return plot_samples(items, path)


def fan_figure(model, split, item: dict, path: str | Path, *, levels: int = 7, num_samples: int = 1,
               steps: int = 2, seed: int = 0, start: str = "left", end: str = "straight") -> Path:
    """`plot_fan` of one scene: `levels` commands from `start` to `end`, the same noise for each."""
    from mojito.eval.instructions import plan_commands
    from mojito.instruct import interpolate

    commands = interpolate(start, end, levels)
    plans = plan_commands(model, item, commands, num_samples=num_samples, steps=steps, seed=seed)
    return plot_fan(split.scoring_scene(item["token"]), np.linspace(0, 1, levels), plans, path,
                    title=f"scene {item['token'][:12]}: {start} → {end}", start=start, end=end)


# --- the demo report's section ----------------------------------------------------------------------------

REPORT_MARKER = "## Instruction following, diverse trajectories, attention"
DEFAULT_EXIT_SCENES = 48  # junction scenes whose exits the report measures (2 x S plans and 2 x S scores each)


def _spread(items: list, n: int) -> list:
    """At most n items, evenly spaced over the list."""
    return items[:: max(1, len(items) // n)][:n]


def exits_section(model, data, entering: list[str], out: Path, shown, split: str, num_samples: int,
                seed: int, limit: int) -> list[str]:
    """The report's exits paragraph: the shown scenes again with the command withheld, and the measures of
    `mojito.eval.exits` over the `entering` junction scenes (a note when the split has none)."""
    from mojito.eval.exits import FOLLOW_BAR, SPREAD_BAR, TURN_HEADING, exit_study

    if not entering:
        return [f"No scene of the `{split}` split has an expert future that enters an intersection within the "
                "4 s horizon, so the exits at junctions are not measured here.", ""]
    f_unknown = samples_figure(model, data, shown, out / "samples_unknown.png", num_samples=num_samples,
                               seed=seed, command="unknown")
    s = exit_study(model, data, entering, num_samples=num_samples, seed=seed).summary()
    return ["#### Exits at junctions", "",
            "The scenes above are junction scenes (the expert's future enters an intersection within the 4 s "
            "horizon). The same scenes and noise with the command withheld (NAVSIM's one-hot \"unknown\"):", "",
            f"![samples, command withheld]({f_unknown.name})", "",
            f"A sample's exit is its final heading relative to the ego (left above +{TURN_HEADING} rad, right below "
            f"−{TURN_HEADING} rad, else straight); it is legal when the sample stays in the drivable area (DAC 1) "
            f"and the junction has a lane connector that way. Over {s['junction_scenes']} junction scenes of the "
            f"`{split}` split (at most {limit} are measured, spread over the split, to keep the report quick), "
            f"{num_samples} samples each:", "",
            f"- Command withheld: the samples reach at least two distinct legal exits in "
            f"**{100 * s['two_legal_exits_unknown']:.0f} %** of the scenes (the bar: ≥ 2 distinct legal exits in "
            f"≥ {100 * SPREAD_BAR:.0f} % of the scenes); mFDE {s['mfde_unknown']:.1f} m, MD {s['md_unknown']:.2f}.",
            f"- Recorded command: **{100 * s['on_command_recorded']:.0f} %** of the "
            f"{s['commanded_samples']} samples under a left, straight or right command take that exit legally "
            f"(the bar: ≥ {100 * FOLLOW_BAR:.0f} %; the expert's own future does in "
            f"{100 * s['on_command_expert']:.0f} % of these scenes, as the recorded command looks 20 m ahead; "
            f"over the scenes where it does, {100 * s['on_command_where_expert']:.0f} % of the samples do); "
            f"mFDE {s['mfde_recorded']:.1f} m, MD {s['md_recorded']:.2f}.",
            ""]


def capabilities_report(out: str | Path, world: str | Path, checkpoint: str | Path, *, split: str = "test",
                        num_samples: int = 8, scenes: int = 6, seed: int = 0,
                        exit_scenes: int = DEFAULT_EXIT_SCENES) -> str:
    """The report section of the paper's qualitative claims for a trained checkpoint, figures written to `out`:
    instructions at a junction, the left/right command-following rate over the split's junction scenes, S
    samples per junction scene under the recorded command and with it withheld, the exits they take over at
    most `exit_scenes` junction scenes (`mojito.eval.exits`), the left → straight fan, and attention over the
    camera strip; then any study tables found under `out/study/*/table.md`."""
    from mojito.agents import load_checkpoint_model
    from mojito.data.dataset import collate
    from mojito.data.split import Split
    from mojito.eval.exits import junction_scenes
    from mojito.eval.instructions import command_following, plan_commands
    from mojito.instruct import instruct

    out = Path(out)
    model = load_checkpoint_model(str(checkpoint))
    data = Split(world, split)
    junctions = data.junction_tokens()
    tokens = junctions or data.scored_tokens()
    feats = data.features(model.config, tokens, progress=False)
    follow = command_following(model, feats, num_samples=4, seed=seed) if junctions else None
    first = feats[0]
    texts = ("turn left at the next junction", "go straight", "turn right at the next junction")
    parsed = [instruct(t) for t in texts]
    plans = plan_commands(model, first, np.stack([p.vector for p in parsed]), num_samples=3, seed=seed)
    f_instr = plot_instructions(data.scoring_scene(first["token"]),
                                {f'"{p.text}" → {p.command.name}': pl for p, pl in zip(parsed, plans)},
                                out / "instructions.png", title=f"scene {first['token'][:12]}",
                                ground_truth=first["target"].numpy())
    entering = junction_scenes(data, limit=exit_scenes)
    if entering:
        shown = data.features(model.config, _spread(entering, scenes), progress=False)
    else:
        shown = torch.utils.data.Subset(feats, _spread(list(range(len(feats))), scenes))
    f_samples = samples_figure(model, data, shown, out / "samples.png", num_samples=num_samples, seed=seed)
    exit_lines = exits_section(model, data, entering, out, shown, split, num_samples, seed, exit_scenes)
    f_fan = fan_figure(model, data, first, out / "instruction_fan.png", seed=seed)
    maps = attention_maps(model, collate([first]), seed=seed)[0]
    f_attn = plot_attention(stitched_camera(data, first["token"]), maps, out / "attention.png",
                            title=f"scene {first['token'][:12]}")
    lines = [REPORT_MARKER, "",
             "MOJITO follows language through its command input: `mojito.instruct` maps each instruction to a "
             "command vector (left / straight / right / unknown, with mixtures such as slight left), which "
             "replaces the scene's recorded command. Blue: left, green: straight, red: right; dotted: the expert.",
             "", f"![instructions]({f_instr.name})", ""]
    if follow is not None:
        s = follow.summary()
        lines += [f"Over the {s['junction_scenes']} junction scenes of the `{split}` split (an intersection within "
                  f"35 m ahead), the \"turn left\" plan ends left of the \"turn right\" plan in "
                  f"**{100 * s['left_of_right']:.0f} %** of scenes, and on the correct side of the ego for both in "
                  f"{100 * s['correct_sides']:.0f} % (mean endpoint lateral offset {s['mean_y_left']:+.1f} m under "
                  f"left, {s['mean_y_right']:+.1f} m under right; mean of 4 samples each).", ""]
    lines += ["### Diverse trajectories", "",
              f"{num_samples} diffusion samples per scene under the recorded command, with the mean pairwise final "
              "displacement (mFDE) and DiffusionDrive's mode diversity (MD).", "", f"![samples]({f_samples.name})", "",
              *exit_lines,
              "### Continuous instructions", "",
              "The command vector blended from left (0) to straight (1) in 7 steps, the same noise for each "
              "(paper Fig. (b)).", "", f"![instruction fan]({f_fan.name})", "",
              "### Action-to-image attention", "",
              "Each Modal Joint Attention block's attention from the 8 waypoint queries to the image patches "
              "(averaged over heads, queries and solver evaluations), over the stitched camera strip.", "",
              f"![attention]({f_attn.name})", ""]
    for table in sorted((out / "study").glob("*/table.md")):
        lines += [table.read_text(), ""]
    return "\n".join(lines)

