"""`mojito tokenize` and the generated driving-like scan."""

from __future__ import annotations

import numpy as np
import pytest

import mojito
from mojito.cli.main import main
from mojito.lidar import driving_cloud


def test_driving_cloud_is_deterministic_and_driving_like():
    a, b = driving_cloud(16, 600, seed=3), driving_cloud(16, 600, seed=3)
    np.testing.assert_array_equal(a, b)
    assert a.shape[1] == 6 and a.dtype == np.float32 and 0.5 * 16 * 600 < len(a) <= 16 * 600
    ground = np.abs(a[:, 2]) < 0.1
    assert 0.2 < ground.mean() < 0.95                           # a road surface, and things on it
    assert set(np.unique(a[:, 4]).tolist()) <= set(range(16))  # ring ids
    tok = mojito.pillar_group(a, seed=0)
    assert tok.mask.sum() > 100


def test_tokenize_command(tmp_path, capsys):
    path = tmp_path / "scan.pcd"
    mojito.write_pcd(path, driving_cloud(16, 400, seed=1), ["x", "y", "z", "intensity", "ring", "lidar_info"])
    rc = main(["tokenize", str(path), "--repeat", "2", "--fps-knn", "--save", str(tmp_path / "t.npz"),
               "--plot", str(tmp_path / "bev.png")])
    out = capsys.readouterr().out
    assert rc == 0
    assert "generated a driving-like scan" in out and f"read {path}" in out
    assert out.count("pillar_group (") == 2 and "fps_knn_group" in out and "ms" in out
    saved = np.load(tmp_path / "t.npz")
    assert saved["points"].shape == (512, 64, 3) and (tmp_path / "bev.png").stat().st_size > 1000
    assert main(["tokenize", "--no-generated"]) == 1


def test_importing_mojito_imports_neither_torch_nor_threads():
    import subprocess
    import sys

    code = ("import sys, threading, mojito; mojito.pillar_group(__import__('numpy').zeros((5, 3), 'f4'), seed=0); "
            "print('torch' in sys.modules, threading.active_count())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "1"]


def test_tokenize_refuses_fewer_than_one_timed_run(capsys):
    """A median over zero runs used to be printed as a time."""
    for repeat in ("0", "-3", "two"):
        with pytest.raises(SystemExit) as e:
            main(["tokenize", "--repeat", repeat])
        assert e.value.code == 2
        assert "--repeat: expected an int >= 1" in capsys.readouterr().err
