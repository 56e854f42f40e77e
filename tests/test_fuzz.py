"""The in-repo fuzzer (fuzz/): the runner catches a crash, a hang and an escaping exception, saves each input
and goes on; mutation is deterministic; the committed corpora are the targets' seeds, replay clean, and a
short run of every target finds nothing."""

from __future__ import annotations

import os
import random
import sys
import time
from pathlib import Path

import pytest

import mojito

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from fuzz.engine import Mutator  # noqa: E402
from fuzz.runner import Limits, fuzz, replay  # noqa: E402
from fuzz.targets import Target, load_targets  # noqa: E402


def _canary(data: bytes) -> None:
    """b"\\x01": abort (a signal), b"\\x02": hang, b"\\x03": RuntimeError (an escape), b"\\x04": ValueError
    (refused); anything else returns."""
    if data == b"\x01":
        os.abort()
    if data == b"\x02":
        time.sleep(600)
    if data == b"\x03":
        raise RuntimeError("not an expected error type")
    if data == b"\x04":
        raise ValueError("refused")


CANARY = Target("canary", run=_canary)


@pytest.fixture
def importable_tests(monkeypatch):
    """Workers can import this module (the canary is "test_fuzz:CANARY")."""
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(REPO / "tests"), os.environ.get("PYTHONPATH", "")]))


def test_runner_reports_each_crash_hang_and_escape_and_goes_on(tmp_path, importable_tests):
    inputs = [b"\x00", b"\x01", b"\x00", b"\x02", b"\x03", b"\x04", b"\x00"]
    report = replay("test_fuzz:CANARY", inputs, limits=Limits(timeout=2), out_dir=tmp_path)
    assert report.inputs == 7 and report.returned == 3  # every input ran, in fresh workers after the failures
    found = {f.kind: f for f in report.findings}
    assert sorted(found) == ["crash", "escape", "hang"] and len(report.findings) == 3
    assert found["crash"].path.read_bytes() == b"\x01" and "worker died" in found["crash"].detail
    assert found["hang"].path.read_bytes() == b"\x02" and "no result after 2 s" in found["hang"].detail
    assert found["escape"].path.read_bytes() == b"\x03" and "RuntimeError" in found["escape"].detail
    assert Path(f"{found['escape'].path}.txt").read_text() == found["escape"].detail
    assert "1 crashes, 1 hangs, 1 escapes" in report.summary()


def test_mutation_is_deterministic_and_bounded():
    corpus = [b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nWIDTH 1\nDATA ascii\n1 2 3\n", bytes(range(256))]

    def run(seed: int) -> list[bytes]:
        rng = random.Random(seed)
        m = Mutator(rng, (b"SIZE", b"COUNT"), max_size=300)
        return [m.mutate(rng.choice(corpus), corpus) for _ in range(300)]

    a = run(7)
    assert a == run(7) and a != run(8)
    assert all(len(x) <= 300 for x in a)
    assert sum(x not in corpus for x in a) > 270
    assert any(b"COUNT" in x for x in a) and any(b"\n \n" in x or b"\n\t\n" in x for x in a)


def test_the_committed_corpora_are_the_targets_seeds():
    """`python -m fuzz seeds NAME` writes them; a seed changed without rewriting its corpus fails here."""
    targets = load_targets()
    assert {"pcd", "pillar_group", "fps_knn_group"} <= set(targets)
    for t in targets.values():
        committed = {p.name: p.read_bytes() for p in sorted(t.corpus_dir.glob("*"))}
        assert committed == t.seeds(), t.name


def test_reproducers_in_the_pcd_corpus_are_refused():
    regress = sorted((REPO / "fuzz/corpus/pcd").glob("regress_*"))
    assert len(regress) >= 6
    for path in regress:
        with pytest.raises(ValueError, match="corrupt PCD file"):
            mojito.read_pcd(path)


@pytest.mark.parametrize("name", ["pcd", "pillar_group", "fps_knn_group", "openscene_log", "submission", "scene_file"])
def test_the_corpus_replays_clean(tmp_path, name):
    report = replay(name, jobs=2, out_dir=tmp_path)
    assert report.inputs >= len(load_targets()[name].seeds()) and not report.findings, report.summary()


# (target, inputs, how many must get past the checks: pickles and zips are mostly refused whole once mutated)
@pytest.mark.parametrize("name, n, accepted", [("pcd", 400, 40), ("pillar_group", 300, 30), ("fps_knn_group", 150, 15),
                                               ("openscene_log", 200, 3), ("submission", 200, 2),
                                               ("scene_file", 100, 1)])
def test_a_short_run_finds_nothing(tmp_path, name, n, accepted):
    report = fuzz(name, n, seed=2026, jobs=2, batch=100, out_dir=tmp_path)
    assert report.inputs >= n and not report.findings, [f.detail for f in report.findings]
    assert report.returned >= accepted  # the inputs reach the code under test, not only its argument checks


def test_a_short_run_on_the_official_caches_decompressed_finds_nothing(shared, tmp_path):
    """Mutants of the official metric caches as plain pickles reach the unpickler (most xz mutants stop at the
    checksum): each loads or is refused."""
    report = fuzz("metric_cache_pickle", 300, seed=2026, jobs=2, batch=100, out_dir=tmp_path)
    assert report.inputs >= 300 and not report.findings, [f.detail for f in report.findings]
    assert report.returned >= 10
