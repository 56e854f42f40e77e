"""Point-cloud readers: every file in ../shared/data against its manifest, PCL round trips for each
encoding and field type, NAVSIM's merged-cloud layout, and corrupt / truncated / missing files."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

import mojito
from mojito.lidar import LidarFileNotFoundError, read_kitti_bin, read_nuscenes_bin

NP_TYPES = {("F", 4): np.float32, ("F", 8): np.float64, ("U", 4): np.uint32, ("U", 1): np.uint8,
            ("I", 4): np.int32, ("U", 2): np.uint16, ("I", 2): np.int16, ("I", 1): np.int8}


def manifest_entries(shared, formats):
    m = json.loads((shared / "data/manifest.json").read_text())
    return [e for e in m["files"] if e["format"] in formats]


def check_columns(values, names, entry):
    assert names == list(entry["fields"])
    assert values.shape == (entry["num_points"], len(names))
    for j, (name, ref) in enumerate(entry["fields"].items()):
        col = values[:, j]
        dtype = np.dtype(ref["dtype"])
        if dtype.kind == "f":
            exact = col.astype(dtype)
            assert hashlib.sha256(exact.tobytes()).hexdigest() == ref["sha256_le"], name  # bit for bit
            finite = exact[np.isfinite(exact)]
            assert np.isnan(exact).sum() == ref["nan_count"]
            assert finite.min() == ref["min"] and finite.max() == ref["max"]
            assert finite.astype(np.float64).mean() == pytest.approx(ref["mean"], rel=1e-6)
        else:  # integer fields are exact in float64
            exact = col.astype(np.float64)
            assert np.array_equal(exact, np.round(exact))
            assert hashlib.sha256(exact.astype(dtype).tobytes()).hexdigest() == ref["sha256_le"], name
            assert exact.min() == ref["min"] and exact.max() == ref["max"]


def test_every_pcd_file_matches_its_manifest(shared):
    entries = manifest_entries(shared, {"pcd"})
    assert {e["pcd_header"]["data"] for e in entries} == {"ascii", "binary", "binary_compressed"}
    for e in entries:
        values64, names = mojito.read_pcd(shared / "data" / e["file"], dtype=np.float64)
        check_columns(values64, names, e)
        values32, names32 = mojito.read_pcd(str(shared / "data" / e["file"]))
        assert values32.dtype == np.float32 and names32 == names
        np.testing.assert_array_equal(values32, values64.astype(np.float32))
        first = e.get("first_finite_point", {"index": 0, "values": e["first_point"]})
        np.testing.assert_array_equal(values64[first["index"]], np.array(first["values"], np.float64))
        assert np.isfinite(values64[:, :3]).all(1).sum() == e["finite_xyz_points"]


def test_raw_bin_files_match_their_manifest(shared):
    for e in manifest_entries(shared, {"nuscenes_lidar_pcd_bin", "kitti_velodyne_bin"}):
        path = shared / "data" / e["file"]
        values, names = mojito.read_lidar(path)
        check_columns(values, names, e)
        reader = read_nuscenes_bin if e["format"].startswith("nuscenes") else read_kitti_bin
        np.testing.assert_array_equal(reader(path), values)
        np.testing.assert_array_equal(values[-1], np.float32(e["last_point"]))
        assert values.dtype == np.float32 and values.flags.c_contiguous


def test_reference_pillar_counts_of_the_real_scans(shared):
    """The manifest's PointPillars-grid counts (float32 binning) through pillar_group's own binning."""
    for e in manifest_entries(shared, {"nuscenes_lidar_pcd_bin", "kitti_velodyne_bin"}):
        ref = e.get("reference_pillars")
        if not ref:
            continue
        pts = mojito.read_lidar(shared / "data" / e["file"])[0]
        want = ref["float32"] if not ref["float32_agrees"] else ref["float64"]
        r = ref["point_cloud_range"]
        grid = (want["grid_nx"], want["grid_ny"])
        tok = mojito.pillar_group(pts, x_range=(r[0], r[3]), y_range=(r[1], r[4]), z_range=(r[2], r[5]),
                                  grid=grid, num_pillars=grid[0] * grid[1], points_per_pillar=1, seed=0)
        assert tok.mask.sum() == want["non_empty_pillars"]
        assert tok.counts.sum() == want["points_in_range"]
        assert tok.counts.max() == want["max_points_per_pillar"]


ENCODINGS = ["ascii", "binary", "binary_compressed"]


@pytest.mark.parametrize("encoding", ENCODINGS)
def test_round_trip_every_field_type(tmp_path, encoding):
    rng = np.random.default_rng(0)
    n = 777
    types = [np.float32, np.float64, np.int8, np.uint8, np.int16, np.uint16, np.int32, np.uint32]
    cols = [rng.normal(0, 100, n).astype(np.float32), rng.normal(0, 1e6, n)]
    for t in types[2:]:
        info = np.iinfo(t)
        cols.append(rng.integers(info.min, info.max, n, endpoint=True).astype(np.float64))
    cols[0][5] = np.nan
    values = np.column_stack(cols)
    names = ["x", "y", "i8", "u8", "i16", "u16", "i32", "u32"]
    path = tmp_path / f"cloud_{encoding}.pcd"
    mojito.write_pcd(path, values, names, encoding=encoding, types=types)
    header = path.read_bytes()[:400].decode("latin1")
    assert f"DATA {encoding}" in header and "TYPE F F I U I U I U" in header
    got, got_names = mojito.read_pcd(path, dtype=np.float64)
    assert got_names == names
    want = values.copy()
    want[:, 0] = want[:, 0].astype(np.float32)
    np.testing.assert_array_equal(got, want)  # NaN compares equal in assert_array_equal


@pytest.mark.parametrize("encoding", ENCODINGS)
def test_navsim_merged_cloud_layout_round_trip(tmp_path, encoding):
    cloud = mojito.lidar.driving_cloud(16, 360, seed=1)
    names = ["x", "y", "z", "intensity", "ring", "lidar_info"]
    path = tmp_path / "merged.pcd"
    mojito.write_pcd(path, cloud, names, encoding=encoding)
    got, got_names = mojito.read_pcd(path)
    assert got_names == names
    np.testing.assert_array_equal(got, cloud)
    np.testing.assert_array_equal(mojito.read_lidar(path)[0], cloud)


def test_navsim_zero_padding_after_the_last_record_is_ignored(tmp_path):
    cloud = mojito.lidar.driving_cloud(8, 100, seed=2)
    path = tmp_path / "padded.pcd"
    mojito.write_pcd(path, cloud, ["x", "y", "z", "intensity", "ring", "lidar_info"])
    with open(path, "ab") as f:
        f.write(b"\0" * 4096)
    np.testing.assert_array_equal(mojito.read_pcd(path)[0], cloud)


def test_multi_count_fields_become_numbered_columns(tmp_path):
    path = tmp_path / "count.pcd"
    rows = [[1.0, 2.0, 3.0, 4.0, 5.0], [6.0, 7.0, 8.0, 9.0, 10.0]]
    body = "\n".join(" ".join(str(v) for v in r) for r in rows)
    path.write_text("VERSION 0.7\nFIELDS x y z h\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 2\nWIDTH 2\n"
                    f"HEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n{body}\n")
    values, names = mojito.read_pcd(path)
    assert names == ["x", "y", "z", "h_0", "h_1"]
    np.testing.assert_array_equal(values, np.float32(rows))


# ---------------------------------------------------------------- bad files
def test_missing_file(tmp_path):
    for reader in (mojito.read_pcd, mojito.read_lidar, read_kitti_bin):
        with pytest.raises(ValueError, match="no such"):
            reader(tmp_path / "nope.pcd")
        with pytest.raises(FileNotFoundError):
            reader(tmp_path / "nope.bin")
    assert issubclass(LidarFileNotFoundError, ValueError)
    with pytest.raises(TypeError):
        mojito.read_pcd(42)


def _valid_pcd(tmp_path, encoding, n=500):
    rng = np.random.default_rng(3)
    path = tmp_path / f"ok_{encoding}.pcd"
    mojito.write_pcd(path, rng.normal(size=(n, 4)).astype(np.float32), ["x", "y", "z", "intensity"],
                     encoding=encoding)
    return path.read_bytes()


@pytest.mark.parametrize("encoding", ENCODINGS)
def test_truncated_files_raise_value_error(tmp_path, encoding):
    data = _valid_pcd(tmp_path, encoding)
    header_end = data.index(b"DATA") + len(f"DATA {encoding}\n")
    # where the payload ends (PCL's binary writers pad the file to whole pages after it)
    if encoding == "ascii":
        end = len(data.rstrip(b"\n")) - 1  # drop the last digit: the last point is incomplete ...
        end = data.rindex(b" ", 0, end)  # ... and its last value altogether
    elif encoding == "binary":
        end = header_end + 500 * 16
    else:
        end = header_end + 8 + int(np.frombuffer(data[header_end:header_end + 4], "<u4")[0])
    cuts = [10, data.index(b"POINTS"), header_end - 3, header_end + 4, (header_end + end) // 2, end - 1]
    for cut in cuts:
        path = tmp_path / f"cut_{cut}.pcd"
        path.write_bytes(data[:cut])
        with pytest.raises(ValueError, match="PCD"):
            mojito.read_pcd(path)


@pytest.mark.parametrize("encoding", ENCODINGS)
def test_corrupt_files_never_crash(tmp_path, encoding):
    """Random byte damage anywhere gives a ValueError or a well-formed result, never a crash or a hang."""
    data = _valid_pcd(tmp_path, encoding, n=200)
    rng = np.random.default_rng(4)
    for trial in range(60):
        damaged = bytearray(data)
        for pos in rng.integers(0, len(data) if trial % 2 else 120, rng.integers(1, 6)):
            damaged[pos] = int(rng.integers(0, 256))
        path = tmp_path / f"bad_{trial}.pcd"
        path.write_bytes(bytes(damaged))
        try:
            values, names = mojito.read_pcd(path)
        except ValueError:
            continue
        assert values.ndim == 2 and values.shape[1] == len(names)


@pytest.mark.parametrize("text", [
    b"",
    b"not a pcd file at all\n",
    b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA binary\n",
    b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA ascii\n1 2 3\n",
    b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA nonsense\n",
    b"VERSION 0.7\nFIELDS x\nSIZE 4\nTYPE F\nCOUNT 1\nWIDTH 99999999\nHEIGHT 99999999\nPOINTS 1\nDATA binary\n\0\0\0\0",
])
def test_malformed_headers_raise_value_error(tmp_path, text):
    path = tmp_path / "bad.pcd"
    path.write_bytes(text)
    with pytest.raises(ValueError):
        mojito.read_pcd(path)


def test_bin_with_a_partial_record_raises(tmp_path):
    path = tmp_path / "scan.bin"
    path.write_bytes(np.zeros(4 * 10 + 1, np.float32).tobytes())
    with pytest.raises(ValueError, match="whole number"):
        read_kitti_bin(path)
    with pytest.raises(ValueError, match="unknown point-cloud file type"):
        (tmp_path / "scan.xyz").write_text("1 2 3\n")
        mojito.read_lidar(tmp_path / "scan.xyz")


def test_write_pcd_bad_arguments(tmp_path):
    pts = np.zeros((3, 3), np.float32)
    with pytest.raises(ValueError, match="one name"):
        mojito.write_pcd(tmp_path / "a.pcd", pts, ["x", "y"])
    with pytest.raises(ValueError, match="encoding"):
        mojito.write_pcd(tmp_path / "a.pcd", pts, ["x", "y", "z"], encoding="zip")
    with pytest.raises(TypeError, match="field type"):
        mojito.write_pcd(tmp_path / "a.pcd", pts, ["x", "y", "z"], types=[np.complex64] * 3)
    with pytest.raises(ValueError, match="whitespace"):
        mojito.write_pcd(tmp_path / "a.pcd", pts, ["x", "y y", "z"])


def test_highly_compressible_cloud_round_trips(tmp_path):
    """All zeros: LZF's best ratio (~88x), just inside the reader's sanity bound on the uncompressed size."""
    path = tmp_path / "zeros.pcd"
    zeros = np.zeros((200_000, 4), np.float32)
    mojito.write_pcd(path, zeros, ["x", "y", "z", "intensity"], encoding="binary_compressed")
    np.testing.assert_array_equal(mojito.read_pcd(path)[0], zeros)
