"""A user's mistake on the command line is one line on stderr and exit status 2, never a traceback."""

from __future__ import annotations

import subprocess
import sys


def _mojito(*args: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mojito.cli", *args], cwd=cwd, capture_output=True, text=True)


def test_score_out_a_folder(tmp_path):
    (tmp_path / "scenes").mkdir()
    traj = tmp_path / "t.npz"
    traj.write_bytes(b"")
    out = _mojito("score", str(tmp_path / "scenes"), str(traj), "--out", str(tmp_path), cwd=tmp_path)
    assert out.returncode == 2 and "Traceback" not in out.stderr and "is a folder" in out.stderr


def test_train_out_a_file(tmp_path):
    target = tmp_path / "run"
    target.write_text("a file the user wrote")
    out = _mojito("train", "--data", str(tmp_path), "--out", str(target), "--device", "cpu", cwd=tmp_path)
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
    assert target.read_text() == "a file the user wrote"


def test_train_lr_nan(tmp_path):
    out = _mojito("train", "--data", str(tmp_path), "--lr", "nan", cwd=tmp_path)
    assert out.returncode == 2 and "Traceback" not in out.stderr
