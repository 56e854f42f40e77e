"""The package imports from anywhere and exposes its compiled core."""

import subprocess
import sys


def test_import_from_another_directory(tmp_path):
    out = subprocess.run(
        [sys.executable, "-c", "import mojito, mojito._core; print(mojito.__version__)"],
        cwd=tmp_path, capture_output=True, text=True, check=True,
    )
    assert out.stdout.strip() == __import__("mojito").__version__


def test_cli_reports_a_user_error_in_one_line(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "report.md").write_text("an earlier run")
    out = subprocess.run([sys.executable, "-m", "mojito.cli.main", "demo", "--out", str(run)],
                         cwd=tmp_path, capture_output=True, text=True)
    assert out.returncode == 2
    assert out.stderr.startswith("mojito demo: error: ") and "--overwrite" in out.stderr
    assert "Traceback" not in out.stderr
    assert (run / "report.md").read_text() == "an earlier run"
