"""Diversity measures of sampled trajectories, against hand-computable cases and shapely's buffered areas."""

import numpy as np
import pytest

from mojito.eval.diversity import footprints, mean_pairwise_fde, mode_diversity


def straight(length: float, lateral: float = 0.0) -> np.ndarray:
    t = np.linspace(1 / 8, 1, 8)
    return np.stack([length * t, lateral * t**2, np.zeros(8)], -1)


def test_identical_samples_have_no_diversity():
    s = np.stack([straight(20)] * 4)
    assert mean_pairwise_fde(s) == 0.0
    assert mode_diversity(s) == pytest.approx(0.0, abs=1e-12)


def test_pairwise_fde_by_hand():
    s = np.stack([straight(10, 0), straight(10, 3), straight(10, -3)])
    assert mean_pairwise_fde(s) == pytest.approx((3 + 3 + 6) / 3)
    assert mean_pairwise_fde(s[:1]) == 0.0


def test_disjoint_fans_score_higher():
    narrow = np.stack([straight(30, d) for d in (-0.2, 0.0, 0.2)])
    wide = np.stack([straight(30, d) for d in (-12.0, 0.0, 12.0)])
    assert 0 < mode_diversity(narrow) < mode_diversity(wide) < 1


def test_footprint_area_matches_shapely_buffer():
    pytest.importorskip("shapely")
    from shapely.geometry import LineString

    traj = straight(25, 6)
    area = footprints(traj[None], half_width=1.0, resolution=0.05)[0].sum() * 0.05**2
    line = LineString(np.vstack([[0, 0], traj[:, :2]]))
    assert area == pytest.approx(line.buffer(1.0).area, rel=0.01)


def test_bad_input():
    with pytest.raises(ValueError, match="shape"):
        mode_diversity(np.zeros((8, 3)))
    with pytest.raises(ValueError, match="NaN"):
        mean_pairwise_fde(np.full((2, 8, 3), np.nan))
