"""Hostile LiDAR input: every reproducer of a crash, a huge allocation or silently wrong output that the
readers and tokenisers once had. Each runs in a fresh interpreter under a 3 GiB address-space limit and
must end, within seconds, in ValueError/TypeError with a message saying what was wrong, or in the right
result: never a signal, a hang, a MemoryError or another exception."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import mojito

# The child: limit the address space (not under ASan, which reserves terabytes of shadow memory and has its
# own allocation limit), run the case's code with `path` and `np` bound, and report how it ended.
CHILD = r"""
import os, resource, sys
if "libasan" not in os.environ.get("LD_PRELOAD", ""):
    resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))
import numpy as np
import mojito
path = sys.argv[1]
try:
    exec(sys.argv[2])
except (ValueError, TypeError) as e:
    print("raised", type(e).__name__, e)
else:
    print("returned")
"""


def run_isolated(code: str, data: bytes | None, tmp_path: Path, timeout: float = 30) -> str:
    """How `code` ended in its own interpreter ("raised <type> <message>" or "returned"), after asserting
    that it exited normally: an escaping exception, a signal or a timeout fails the test."""
    path = tmp_path / "input.pcd"
    if data is not None:
        path.write_bytes(data)
    env = dict(os.environ)  # the child imports the same mojito as this process
    env["PYTHONPATH"] = os.pathsep.join([str(Path(mojito.__file__).parents[1]), env.get("PYTHONPATH", "")])
    p = subprocess.run([sys.executable, "-c", CHILD, str(path), code], capture_output=True, text=True,
                       timeout=timeout, env=env)
    assert p.returncode == 0, f"exit status {p.returncode} (negative: a signal)\n{p.stderr[-4000:]}"
    return p.stdout.strip().splitlines()[-1]


def expect(outcome: str, kind: str, words: str) -> None:
    assert outcome.startswith(f"raised {kind} "), outcome
    assert words in outcome, outcome


# ---------------------------------------------------------------- PCD files
XYZ = ["VERSION 0.7", "FIELDS x y z", "SIZE 4 4 4", "TYPE F F F", "COUNT 1 1 1"]
TEN = np.arange(30, dtype=np.float32).reshape(10, 3) + 1


def pcd(lines: list[str], body: bytes = b"") -> bytes:
    return ("\n".join(lines) + "\n").encode() + body


def ten_points(encoding: str = "binary") -> list[str]:
    return XYZ + ["WIDTH 10", "HEIGHT 1", "VIEWPOINT 0 0 0 1 0 0 0", "POINTS 10", f"DATA {encoding}"]


def insert_before(lines: list[str], key: str, extra: str) -> list[str]:
    i = next(i for i, line in enumerate(lines) if line.split()[:1] == [key])
    return lines[:i] + [extra] + lines[i:]


def compressed_ten(tmp_path: Path) -> tuple[list[str], bytes]:
    """The header lines and the body of PCL's own binary_compressed file of TEN."""
    path = tmp_path / "ten.pcd"
    mojito.write_pcd(path, TEN, ["x", "y", "z"], encoding="binary_compressed")
    data = path.read_bytes()
    end = data.index(b"DATA binary_compressed\n") + len(b"DATA binary_compressed\n")
    return data[:end].decode().splitlines(), data[end:]


@pytest.mark.parametrize("key", ["FIELDS", "SIZE", "WIDTH", "DATA"])
@pytest.mark.parametrize("blank", [" ", "\t", " \t \r"])
def test_a_whitespace_only_header_line_is_an_error(tmp_path, key, blank):
    """PCL 1.13 ends the header at such a line: before FIELDS it crashed, before SIZE or WIDTH it gave an
    empty cloud, before DATA ten rows of zeros; the old validator skipped the line."""
    data = pcd(insert_before(ten_points(), key, blank), TEN.tobytes())
    expect(run_isolated("mojito.read_pcd(path)", data, tmp_path), "ValueError", "holds only whitespace")


def test_empty_and_comment_lines_are_still_read(tmp_path):
    lines = insert_before(insert_before(ten_points(), "SIZE", ""), "WIDTH", "# a comment")
    path = tmp_path / "ok.pcd"
    path.write_bytes(pcd(lines, TEN.tobytes()))
    values, names = mojito.read_pcd(path)
    assert names == ["x", "y", "z"]
    np.testing.assert_array_equal(values, TEN)


def test_repeated_size_in_a_compressed_file(tmp_path):
    """SIZE 8 / TYPE F / SIZE 4: PCL kept the float64 type with the float32 offsets and overflowed its heap
    in readBodyBinary (glibc aborted); the validator had checked only the last SIZE."""
    lines, body = compressed_ten(tmp_path)
    i = lines.index("SIZE 4 4 4")
    lines[i:i + 2] = ["SIZE 8 8 8", "TYPE F F F", "SIZE 4 4 4"]
    outcome = run_isolated("mojito.read_pcd(path)", pcd(lines, body), tmp_path)
    expect(outcome, "ValueError", "duplicate header line SIZE")


def test_repeated_count_after_points_in_an_ascii_file(tmp_path):
    """A second COUNT after POINTS: PCL had sized its buffer from the first and wrote past it."""
    lines = insert_before(ten_points("ascii"), "DATA", "COUNT 9 9 9")
    body = "\n".join(" ".join(["1.5"] * 27) for _ in range(10)).encode() + b"\n"
    outcome = run_isolated("mojito.read_pcd(path)", pcd(lines, body), tmp_path)
    expect(outcome, "ValueError", "duplicate header line COUNT")


@pytest.mark.parametrize("extra, key", [("FIELDS x y z", "COUNT"), ("TYPE U U U", "WIDTH"),
                                        ("COLUMNS a b c", "DATA"), ("WIDTH 10", "DATA")])
def test_any_repeated_key_is_an_error(tmp_path, extra, key):
    """A second FIELDS resets PCL's types to float32 and its data was silently reinterpreted."""
    lines = ["VERSION 0.7", "FIELDS x y z", "SIZE 8 8 8", "TYPE F F F", "COUNT 1 1 1", "WIDTH 10",
             "HEIGHT 1", "POINTS 10", "DATA binary"]
    data = pcd(insert_before(lines, key, extra), TEN.astype(np.float64).tobytes())
    word = extra.split()[0].replace("COLUMNS", "FIELDS")
    expect(run_isolated("mojito.read_pcd(path)", data, tmp_path), "ValueError", f"duplicate header line {word}")


@pytest.mark.parametrize("lines, words", [
    (XYZ[:1] + ["FIELDSX x y z"] + XYZ[2:] + ["WIDTH 1", "DATA ascii"], "unknown header line 'FIELDSX'"),
    (XYZ + ["WIDTH 1", "HEIGHT 0", "DATA ascii"], "HEIGHT value '0'"),
    (XYZ + ["WIDTH -1", "DATA ascii"], "WIDTH value '-1'"),
    (XYZ + ["WIDTH 1", "POINTS 2", "DATA ascii"], "POINTS 2 is not WIDTH x HEIGHT"),
    (XYZ + ["WIDTH 1", "VIEWPOINT 0 0 0 1 0 0", "DATA ascii"], "VIEWPOINT needs 7 values"),
    (XYZ + ["WIDTH 1", "DATA ascii binary"], "DATA needs one value"),
    (XYZ + ["WIDTH 1", "DATA binaryX"], "unknown DATA"),
    (XYZ[:3] + ["TYPE F F D", "WIDTH 1", "DATA ascii"], "invalid TYPE/SIZE"),
    (XYZ[:4] + ["COUNT 1 0 1", "WIDTH 1", "DATA ascii"], "COUNT value '0'"),
    (["FIELDS x\x01 y z"] + XYZ[2:] + ["WIDTH 1", "DATA ascii"], "not printable ASCII"),
    (XYZ + ["WIDTH 70000", "HEIGHT 70000", "DATA binary"], "more than 2^32 - 1"),
])
def test_malformed_header_lines_name_the_problem(tmp_path, lines, words):
    expect(run_isolated("mojito.read_pcd(path)", pcd(lines, b"1 2 3\n"), tmp_path), "ValueError", words)


def test_compressed_sizes_of_an_empty_cloud_are_checked(tmp_path):
    """4 KB, WIDTH 0, compressed and uncompressed sizes 0xFFFFFFFF: PCL allocated 8 GiB."""
    data = pcd(XYZ + ["WIDTH 0", "HEIGHT 1", "POINTS 0", "DATA binary_compressed"], b"\xff" * 8)
    data += b"\0" * (4096 - len(data))
    expect(run_isolated("mojito.read_pcd(path)", data, tmp_path), "ValueError", "uncompressed size 4294967295")


def test_an_empty_compressed_cloud_from_pcl_reads(tmp_path):
    path = tmp_path / "empty.pcd"
    mojito.write_pcd(path, np.zeros((0, 3), np.float32), ["x", "y", "z"], encoding="binary_compressed")
    values, names = mojito.read_pcd(path)
    assert values.shape == (0, 3) and names == ["x", "y", "z"]


def test_millions_of_columns_from_a_tiny_header(tmp_path):
    """302 bytes: 16 fields x COUNT 999999 would have made 16 million column names."""
    names = [f"f{i}" for i in range(16)]
    lines = ["FIELDS " + " ".join(names), "SIZE" + " 1" * 16, "TYPE" + " U" * 16, "COUNT" + " 999999" * 16,
             "WIDTH 0", "HEIGHT 1", "POINTS 0", "DATA binary"]
    data = pcd(lines)
    assert len(data) < 310
    expect(run_isolated("mojito.read_pcd(path)", data, tmp_path), "ValueError", "COUNT value '999999'")
    lines[3] = "COUNT" + " 4096" * 16  # each count allowed, their sum (65,536 + 1) not
    lines[0] += " extra"
    lines[1:3] = [lines[1] + " 1", lines[2] + " U"]
    lines[3] += " 1"
    expect(run_isolated("mojito.read_pcd(path)", pcd(lines), tmp_path), "ValueError", "more than 65536 values")


@pytest.mark.parametrize("sizes, words", [
    ((0xFFFFFFF0, 120), "compressed size 4294967280 does not fit"),
    ((0, 120), "compressed size 0 does not fit"),
    ((40, 0xFFFFFFFF), "uncompressed size 4294967295 is not POINTS x 12"),
    ((40, 119), "uncompressed size 119"),
])
def test_compressed_sizes_must_fit_the_file_and_the_header(tmp_path, sizes, words):
    lines, body = compressed_ten(tmp_path)
    data = pcd(lines, np.array(sizes, "<u4").tobytes() + body[8:])
    expect(run_isolated("mojito.read_pcd(path)", data, tmp_path), "ValueError", words)


def test_damaged_lzf_data_is_an_error(tmp_path):
    lines, body = compressed_ten(tmp_path)
    damaged = bytearray(body)
    damaged[8] = 0xFF  # a back-reference before the start of the output
    expect(run_isolated("mojito.read_pcd(path)", pcd(lines, bytes(damaged)), tmp_path), "ValueError", "damaged")


@pytest.mark.parametrize("encoding, words", [("binary", "need 48000000000 bytes"),
                                             ("ascii", "cannot fit in the")])
def test_a_huge_width_needs_the_bytes_to_hold_it(tmp_path, encoding, words):
    lines = XYZ + ["WIDTH 4000000000", "HEIGHT 1", f"DATA {encoding}"]
    expect(run_isolated("mojito.read_pcd(path)", pcd(lines, b"1 2 3\n" * 100), tmp_path), "ValueError", words)


@pytest.mark.parametrize("value, words", [("abc", "'abc' is not a F4 value"), ("1e39", "'1e39' is not a F4"),
                                          ("0x10", "'0x10' is not a F4")])
def test_ascii_values_must_be_numbers_of_their_type(tmp_path, value, words):
    lines = XYZ + ["WIDTH 1", "HEIGHT 1", "POINTS 1", "DATA ascii"]
    outcome = run_isolated("mojito.read_pcd(path)", pcd(lines, f"1 {value} 3\n".encode()), tmp_path)
    expect(outcome, "ValueError", words)


def test_ascii_integer_fields_take_integral_values_in_range(tmp_path):
    lines = ["FIELDS a b c", "SIZE 1 2 8", "TYPE U I U", "WIDTH 3", "HEIGHT 1", "POINTS 3", "DATA ascii"]
    path = tmp_path / "ints.pcd"
    path.write_bytes(pcd(lines, b"255 -32768 18446744073709551615\n+7 3.0 1e3\n\n0 1 nan\n"))
    with pytest.raises(ValueError, match="point 2, field 'c': 'nan' is not a U8 value"):
        mojito.read_pcd(path)
    path.write_bytes(pcd(lines, b"255 -32768 18446744073709551615\n+7 3.0 1e3\n\n0 1 2\n"))
    values, _ = mojito.read_pcd(path, dtype=np.float64)
    np.testing.assert_array_equal(values, [[255, -32768, 2.0**64], [7, 3, 1000], [0, 1, 2]])
    for bad in (b"256 0 0\n", b"0 1.5 0\n", b"0 0 -1\n"):
        path.write_bytes(pcd(lines[:3] + ["WIDTH 1", "DATA ascii"], bad))
        with pytest.raises(ValueError, match="is not a"):
            mojito.read_pcd(path)


def test_ascii_float_specials_and_subnormals(tmp_path):
    lines = XYZ + ["WIDTH 2", "HEIGHT 1", "POINTS 2", "DATA ascii"]
    path = tmp_path / "special.pcd"
    path.write_bytes(pcd(lines, b"nan -inf 1.4e-45\r\nNaN +2.5 -0\n"))
    values, _ = mojito.read_pcd(path)
    assert np.isnan(values[0, 0]) and values[0, 1] == -np.inf and values[0, 2] == np.float32(1.4e-45)
    assert np.isnan(values[1, 0]) and values[1, 1] == 2.5 and np.signbit(values[1, 2])


# ---------------------------------------------------------------- tokenisers
@pytest.mark.parametrize("code", [
    "mojito.pillar_group(np.array([[2.9e38, 0, 0]], np.float32), x_range=(-3e38, 3e38), seed=0)",
    "mojito.pillar_group(np.array([[1e38, 0, 0]], np.float32), x_range=(-1e39, 1e39), seed=0)",
    "mojito.pillar_group(np.array([[1e308, 0, 0]]), x_range=(-1e308, 1e308), seed=0)",
    "mojito.pillar_group(np.array([[0, 1e308, 0]]), y_range=(-1e308, 1e308), seed=0)",
    "mojito.pillar_group_batch([np.zeros((5, 3), 'f4')], x_range=(-1e39, 1e39))",
])
def test_extreme_finite_ranges_are_refused(tmp_path, code):
    """The cell index overflowed int (UBSan: inf is outside the range of int) and a negative cell was
    written: ranges now lie within +-1e38, where every offset is a finite float32."""
    expect(run_isolated(code, None, tmp_path), "ValueError", "must lie within +-1e38")


def test_the_widest_range_allowed_bins_exactly():
    pts = np.array([[9e37, 0.5, 0.0], [-1e38, 0.5, 0.0], [0.0, 0.5, 0.0], [9.9e37, 0.5, 0.0]])
    for dtype in (np.float32, np.float64):
        tok = mojito.pillar_group(pts.astype(dtype), x_range=(-1e38, 1e38), y_range=(0, 1), grid=(32, 1),
                                  num_pillars=4, pad="zeros", seed=0)
        assert sorted(tok.cells[tok.mask].tolist()) == [0, 16, 30, 31]  # floor((x + 1e38) / 6.25e36)
        assert np.isfinite(tok.points).all() and np.isfinite(tok.centers).all()


def test_a_cell_narrower_than_flt_min_is_refused():
    with pytest.raises(ValueError, match="too narrow"):
        mojito.pillar_group(np.zeros((3, 3), np.float32), x_range=(0.0, 1e-40), pad="zeros")


@pytest.mark.parametrize("code, words", [
    ("mojito.pillar_group_batch([], num_pillars=2000)", "pad='zeros'"),
    ("mojito.pillar_group_batch([], x_range=(0, 1e-300))", "too narrow"),
    ("mojito.pillar_group(np.zeros((9, 3), 'f4'), points_per_pillar=10**6)", "more than the 2^27"),
    ("mojito.pillar_group_batch([np.zeros((9, 3), 'f4')] * 50, num_pillars=1024, points_per_pillar=1024)",
     "50 clouds of 3145728 values"),
    ("mojito.pillar_group(np.zeros((9, 3), 'f4'), grid=(32768, 32768), pad='zeros')", "at most 2^24 cells"),
    ("mojito.fps_knn_group(np.zeros((9, 3), 'f4'), num_groups=2**31 - 1, group_size=2**31 - 1)", "2^27"),
    ("mojito.fps_knn_group(np.array([[1e38, 0, 0], [-1e38, 0, 0], [0, 0, 0]], 'f4'), num_groups=3)",
     "|x|, |y|, |z| <= 1e18"),
    ("mojito.fps_knn_group(np.array([[0, 0, 0], [0, 0, 1e300]]), num_groups=2)", "row 1 has (0, 0, 1e+300)"),
])
def test_garbage_sizes_and_coordinates_are_refused(tmp_path, code, words):
    expect(run_isolated(code, None, tmp_path), "ValueError", words)


def test_fps_on_huge_but_allowed_coordinates_is_finite():
    pts = np.array([[1e18, 0, 0], [-1e18, 0, 0], [0, 1e18, 0], [0, 0, -1e18], [1, 2, 3]], np.float32)
    tok = mojito.fps_knn_group(pts, num_groups=5, group_size=3)
    assert tok.mask.all() and np.isfinite(tok.points).all()
    assert sorted(tok.cells.tolist()) == [0, 1, 2, 3, 4]


@pytest.mark.parametrize("cols, kind, words", [("2.7", "TypeError", "columns must be an int, got float"),
                                               ("0", "ValueError", "columns must be an int in [1"),
                                               ("True", "TypeError", "bool")])
def test_read_bin_columns_must_be_a_positive_int(tmp_path, cols, kind, words):
    data = np.zeros(12, np.float32).tobytes()
    expect(run_isolated(f"mojito.read_bin(path, {cols})", data, tmp_path), kind, words)
