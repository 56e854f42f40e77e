"""Fuzz target `pcd`: mojito.read_pcd on a file holding the input, in every encoding.

The oracle: read_pcd returns a well-formed table (2-D, one name per column, the dtype asked for) or raises
ValueError/TypeError. Seeds: small files of every encoding and field type written by PCL's writer, files
made by hand (COUNT > 1, organised with NaN, padding fields, NAVSIM's zero padding, empty clouds), the
reproducers of past reader crashes, and the shared PCL files when present."""

from __future__ import annotations

import numpy as np

from fuzz.targets import Target, scratch_file, shared_dir

XYZ = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"


def read(data: bytes) -> None:
    import mojito

    path = scratch_file("input.pcd")
    path.write_bytes(data)
    dtype = np.float64 if len(data) % 2 else np.float32  # both output types, decided by the input
    values, names = mojito.read_pcd(path, dtype=dtype)
    assert values.ndim == 2 and values.shape[1] == len(names), (values.shape, len(names))
    assert values.dtype == dtype and values.flags.c_contiguous


def _written(values: np.ndarray, names: list[str], encoding: str, types: list | None = None) -> bytes:
    """A file from PCL's writer, without the zero pages it pads binary files with."""
    import mojito

    path = scratch_file("seed.pcd")
    mojito.write_pcd(path, values, names, encoding=encoding, types=types)
    data = path.read_bytes()
    end = data.index(b"\nDATA ") + 1
    end = data.index(b"\n", end) + 1
    if encoding == "binary":
        end += len(values) * sum(np.dtype(t or np.float32).itemsize for t in (types or [None] * len(names)))
    elif encoding == "binary_compressed":
        end += 8 + int(np.frombuffer(data[end:end + 4], "<u4")[0])
    else:
        end = len(data)
    return data[:end]


def seeds() -> dict[str, bytes]:
    rng = np.random.default_rng(0)
    out: dict[str, bytes] = {}
    xyz = rng.normal(0, 10, (7, 3)).astype(np.float32)
    types = [np.float32, np.float64, np.int8, np.uint8, np.int16, np.uint16, np.int32, np.uint32]
    every = np.column_stack([rng.integers(-100, 100, 5) for _ in types]).astype(np.float64)
    names = ["f4", "f8", "i1", "u1", "i2", "u2", "i4", "u4"]
    navsim = rng.normal(0, 20, (20, 6)).astype(np.float32)
    for enc in ("ascii", "binary", "binary_compressed"):
        out[f"xyz_{enc}.pcd"] = _written(xyz, ["x", "y", "z"], enc)
        out[f"types_{enc}.pcd"] = _written(every, names, enc, types)
        out[f"empty_{enc}.pcd"] = _written(np.zeros((0, 3), np.float32), ["x", "y", "z"], enc)
    out["navsim_padded_binary.pcd"] = _written(navsim, ["x", "y", "z", "intensity", "ring", "lidar_info"],
                                               "binary") + bytes(64)
    out["count_ascii.pcd"] = ("VERSION 0.7\nFIELDS x y z h\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 3\nWIDTH 2\n"
                              "HEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n"
                              "1 2 3 4 5 6\n7 8 nan 10 11 -inf\n").encode()
    organised = np.arange(18, dtype=np.float32).reshape(6, 3)
    organised[4] = np.nan
    out["organised_binary.pcd"] = (XYZ + "WIDTH 3\nHEIGHT 2\nPOINTS 6\nDATA binary\n").encode() + organised.tobytes()
    padded = np.zeros(4, [("x", "<f4"), ("_", "V4"), ("y", "<f4"), ("z", "<f4")])
    padded["x"], padded["y"], padded["z"] = 1, 2, 3
    out["padding_binary.pcd"] = ("FIELDS x _ y z\nSIZE 4 1 4 4\nTYPE F U F F\nCOUNT 1 4 1 1\nWIDTH 4\nHEIGHT 1\n"
                                 "POINTS 4\nDATA binary\n").encode() + padded.tobytes()
    out["comment_crlf_ascii.pcd"] = (b"# .PCD v0.7\r\nVERSION 0.7\r\nFIELDS x y z\r\nSIZE 4 4 4\r\nTYPE F F F\r\n"
                                     b"\r\nWIDTH 2\r\nHEIGHT 1\r\nPOINTS 2\r\nDATA ascii\r\n1 2 3\r\n4 5 6\r\n")
    # reproducers of crashes of the PCL-based reader (each must now be a ValueError)
    ten = np.arange(30, dtype=np.float32).tobytes()
    tail = "WIDTH 10\nHEIGHT 1\nPOINTS 10\nDATA binary\n"
    out["regress_blank_before_fields.pcd"] = ("VERSION 0.7\n \n" + XYZ[12:] + tail).encode() + ten
    out["regress_blank_before_data.pcd"] = (XYZ + tail.replace("DATA", "\t\nDATA")).encode() + ten
    compressed = _written(np.arange(30, dtype=np.float32).reshape(10, 3), ["x", "y", "z"], "binary_compressed")
    out["regress_repeated_size_compressed.pcd"] = compressed.replace(
        b"SIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n", b"SIZE 8 8 8\nTYPE F F F\nSIZE 4 4 4\nCOUNT 1 1 1\n")
    out["regress_count_after_points_ascii.pcd"] = (
        XYZ + "WIDTH 2\nHEIGHT 1\nPOINTS 2\nCOUNT 9 9 9\nDATA ascii\n" + ("1.5 " * 27 + "\n") * 2).encode()
    head = (XYZ + "WIDTH 0\nHEIGHT 1\nPOINTS 0\nDATA binary_compressed\n").encode() + b"\xff" * 8
    out["regress_empty_huge_lzf_sizes.pcd"] = head + bytes(4096 - len(head))
    fields = " ".join(f"f{i}" for i in range(16))
    out["regress_huge_counts.pcd"] = (f"FIELDS {fields}\nSIZE{' 1' * 16}\nTYPE{' U' * 16}\nCOUNT{' 999999' * 16}\n"
                                      "WIDTH 0\nHEIGHT 1\nPOINTS 0\nDATA binary\n").encode()
    return out


def external_seeds() -> list:
    shared = shared_dir()
    return sorted((shared / "data/pcl").glob("*.pcd")) if shared else []


TARGETS = [Target(
    name="pcd", run=read, seeds=seeds, external_seeds=external_seeds,
    dictionary=(b"VERSION", b"FIELDS", b"COLUMNS", b"SIZE", b"TYPE", b"COUNT", b"WIDTH", b"HEIGHT",
                b"VIEWPOINT", b"POINTS", b"DATA", b"ascii", b"binary", b"binary_compressed", b"_", b"F", b"U",
                b"I", b"nan", b"#", b"0 0 0 1 0 0 0"))]
