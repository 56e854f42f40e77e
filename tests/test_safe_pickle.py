"""mojito.safe_pickle, the one restricted unpickler (mojito's own pickle machine) of metric caches, logs and
submissions.

Round trips against `pickle.loads` of trusted data (every supported dtype, byte order and layout, scalars,
object arrays, protocols 2 to 5, numpy 1 and numpy 2 module paths); each hostile reproducer in its own
subprocess under a 3 GiB address-space limit, which must end normally with a ValueError (and, as a control,
does not through plain `pickle.loads`); bounds; and every official metric cache loaded as CPython's
unpickler with numpy's own reconstructors reads it.
"""

from __future__ import annotations

import bz2
import collections
import gzip
import io
import json
import lzma
import os
import pickle
import pickletools
import struct
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import mojito.safe_pickle as P
from mojito.safe_pickle import UnsafePickleError, loads, read_pickle_file

PROTOCOLS = (2, 3, 4, 5)
DTYPES = ["?", "i1", "u1", "S4", "<i2", ">i2", "<i4", ">i4", "<i8", ">i8", "<u2", ">u2", "<u4", ">u4", "<u8",
          ">u8", "<f2", ">f2", "<f4", ">f4", "<f8", ">f8", "<c8", ">c8", "<c16", ">c16", "<U3", ">U3"]  # fmt: skip


def _load(data: bytes, allowed: dict | None = None, max_bytes: int = 1 << 24, **kw):
    return loads(data, allowed=allowed or {}, what="test", max_bytes=max_bytes, **kw)


def _same(mine, ref) -> None:
    """Equal objects, arrays bit for bit (dtype, shape, layout) and, for this module's, writable and owning."""
    assert type(mine) is type(ref), (type(mine), type(ref))
    if isinstance(ref, np.ndarray):
        assert (mine.dtype.str, mine.shape) == (ref.dtype.str, ref.shape)
        assert (mine.flags.c_contiguous, mine.flags.f_contiguous) == (ref.flags.c_contiguous, ref.flags.f_contiguous)
        assert mine.flags.writeable and mine.flags.owndata
        if ref.dtype.hasobject:
            for a, b in zip(mine.flat, ref.flat):
                _same(a, b)
        else:
            assert mine.tobytes(order="A") == ref.tobytes(order="A")
    elif isinstance(ref, np.generic):
        assert mine.dtype == ref.dtype and mine.tobytes() == ref.tobytes()
    elif isinstance(ref, dict):
        assert list(mine) == list(ref)
        for k in ref:
            _same(mine[k], ref[k])
    elif isinstance(ref, (list, tuple)):
        assert len(mine) == len(ref)
        for a, b in zip(mine, ref):
            _same(a, b)
    elif hasattr(ref, "_args"):  # a stand-in that keeps its REDUCE arguments
        _same(mine._args, ref._args)
    else:
        assert mine == ref


def _arrays() -> list[np.ndarray]:
    """Every dtype and byte order: C, Fortran, non-contiguous, transposed, 0-d and empty."""
    out, base = [], np.arange(12).reshape(3, 4) - 6
    for d in DTYPES:
        kind = np.dtype(d).kind
        a = base.astype("U").astype(d) if kind in "US" else (base + 6 if kind == "u" else base).astype(d)
        out += [a, np.asfortranarray(a), a[:, ::2], a.T, a[1, 2].reshape(()), a[:0], a[:, :0], a.reshape(-1)[:0]]
    return out


def _objects() -> np.ndarray:
    items = [1, "text", None, 2.5, [1, 2], (3, np.arange(2.0)), {"k": np.float32(1.5)}, np.array([b"ab"]), b"x"]
    a = np.empty(len(items), dtype=object)
    for i, v in enumerate(items):
        a[i] = v
    return a


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_arrays_of_every_dtype_and_layout_round_trip(protocol: int) -> None:
    data = pickle.dumps(_arrays(), protocol=protocol)
    mine = _load(data)
    _same(mine, pickle.loads(data))


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_object_arrays_scalars_and_containers_round_trip(protocol: int) -> None:
    obj = _objects()
    shared = np.arange(3)
    scalars = [np.dtype(d).type("ab" if np.dtype(d).kind in "US" else 7) for d in DTYPES]
    value = {
        "objects": obj,
        "objects_2d": np.asfortranarray(np.array([[1, "a"], [None, 2.5]], dtype=object)),
        "objects_empty": np.empty((0, 2), dtype=object),
        "scalars": scalars + [np.float64("nan"), np.bool_(True)],
        "nested": [(shared, {"again": shared}), shared, ((np.int8(3),),)],
        "dtype": np.dtype(">f4"),
        "plain": [1, 2.0, "s", b"b", None, True, (), [], {}, 10**30],
    }
    data = pickle.dumps(value, protocol=protocol)
    mine = _load(data)
    _same(mine, pickle.loads(data))
    nested = mine["nested"]
    assert nested[1] is nested[0][0] is nested[0][1]["again"]  # one array, as pickled


_PLAIN = {"ints": [0, 1, -1, 255, 256, 65535, -(2**31), 2**31, 2**63, -(2**64) - 1, 10**40], "bools": [True, False],
          "floats": [0.0, -0.0, 1.5, -1e300, float("inf")], "text": ["", "a", "é\u20ac\U0001f600", "\n\\'\""],
          "bytes": [b"", b"\x00\xff"], "tuples": [(), (1,), (1, 2), (1, 2, 3), (1, 2, 3, 4), ((1,), ((2,),))],
          "none": None, "nested": {"k": [{"x": (1, [2])}], 3: {4: 5}}, "sets": [set(), {1, 2}, frozenset({(1, 2)})]}


@pytest.mark.parametrize("protocol", (0, 1, 2, 3, 4, 5))
def test_every_opcode_pythons_picklers_write_loads_as_pickle_does(protocol: int) -> None:
    """Plain data at every protocol (0 and 1, the text and early binary opcodes, behind a protocol 2 header as a
    protocol 2 stream may hold them), shared and cyclic references included: equal to `pickle.loads`."""
    cyclic: list = [1]
    cyclic.append(cyclic)
    value = {**_PLAIN, "shared": [_PLAIN["tuples"]] * 3, "cyclic": cyclic}
    data = pickle.dumps(value, protocol=protocol)
    data = data if protocol >= 2 else b"\x80\x02" + data
    builtins = {(m, n): t for m in ("builtins", "__builtin__") for n, t in (("set", set), ("frozenset", frozenset))}
    mine, ref = _load(data, builtins), pickle.loads(data)
    assert mine["cyclic"][1] is mine["cyclic"] and mine["shared"][0] is mine["shared"][2]
    del mine["cyclic"], ref["cyclic"]
    assert mine == ref and repr(mine) == repr(ref)


def test_python2_strings_and_old_style_instances() -> None:
    """SHORT_BINSTRING, BINSTRING and STRING (Python 2's str, read as ASCII text as CPython does); INST and OBJ
    of an allowed callable; a class named by INST without arguments is made by its __new__."""
    for data in (b"\x80\x02U\x03abc.", b"\x80\x02T\x03\x00\x00\x00abc.", b"\x80\x02S'a\\nb'\n.",
                 b"\x80\x02(C\x02abihelpers\nparse\n.", b"\x80\x02(chelpers\nparse\nC\x02abo.",
                 b"\x80\x02(ccollections\nOrderedDict\no.", b"\x80\x02(icollections\nOrderedDict\n."):  # fmt: skip
        allowed = {("helpers", "parse"): _parse, ("collections", "OrderedDict"): collections.OrderedDict}
        assert _load(data, allowed) == pickle.loads(data.replace(b"helpers\nparse", b"builtins\nbytes")), data
    with pytest.raises(ValueError, match="malformed"):
        _load(b"\x80\x02U\x02\xc3\xa9.")  # not ASCII


def _numpy1(data: bytes) -> bytes:
    """The same pickle as numpy 1 writes it (`numpy.core.*` paths), re-encoded opcode by opcode (FRAMEs are
    dropped: framing is optional)."""
    ops = list(pickletools.genops(data))
    ends = [pos for _, _, pos in ops[1:]] + [len(data)]
    out = bytearray()
    for (op, arg, pos), end in zip(ops, ends):
        raw = data[pos:end]
        if op.name == "FRAME":
            continue
        if op.name == "SHORT_BINUNICODE" and arg.startswith("numpy._core"):
            new = arg.replace("numpy._core", "numpy.core").encode()
            raw = b"\x8c" + bytes([len(new)]) + new
        elif op.name == "GLOBAL" and arg.startswith("numpy._core"):
            raw = b"c" + arg.replace("numpy._core", "numpy.core").replace(" ", "\n").encode() + b"\n"
        out += raw
    assert b"numpy._core" not in out and b"numpy.core." in out
    return bytes(out)


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_numpy1_module_paths_load_the_same(protocol: int) -> None:
    value = [_arrays()[::5], _objects(), np.float32(2.5), np.str_("ab")]
    data = pickle.dumps(value, protocol=protocol)
    _same(_load(_numpy1(data)), pickle.loads(data))


# -- hand-written pickles ----------------------------------------------------------------------------------


def _p(obj) -> bytes:
    """The opcodes that push a primitive `obj` (protocol 3: no frame), without PROTO and STOP."""
    return pickle.dumps(obj, protocol=3)[2:-1]


def _global(module: str, name: str) -> bytes:
    return b"\x8c" + bytes([len(module)]) + module.encode() + b"\x8c" + bytes([len(name)]) + name.encode() + b"\x93"


def _dtype_ops(descr: str, state: tuple) -> bytes:
    return _global("numpy", "dtype") + _p((descr, False, True)) + b"R" + _p(state) + b"b"


F8 = _dtype_ops("f8", (3, "<", None, None, None, -1, -1, 0))
OBJ = _dtype_ops("O8", (3, "|", None, None, None, -1, -1, 63))
BAD_OBJ = _dtype_ops("O8", (3, "|", None, None, None, -1, -1, 0))  # flags 0: numpy trusts the bytes as pointers


def _reconstruct(state_ops: bytes | None) -> bytes:
    """numpy's `_reconstruct(ndarray, (0,), b'b')`, then BUILD with the state `state_ops` push (None: no BUILD)."""
    call = _global("numpy.core.multiarray", "_reconstruct") + b"(" + _global("numpy", "ndarray") + _p((0,)) + \
        _p(b"b") + b"tR"  # fmt: skip
    return call if state_ops is None else call + state_ops + b"b"


def _bytearray(buf: bytes) -> bytes:
    return b"\x96" + struct.pack("<Q", len(buf)) + buf  # BYTEARRAY8, as protocol 5 writes an in-band buffer


def _frombuffer(buf: bytes, dtype: bytes, shape: tuple, order: str = "C") -> bytes:
    return _global("numpy.core.numeric", "_frombuffer") + b"(" + _bytearray(buf) + dtype + _p(shape) + \
        _p(order) + b"tR"  # fmt: skip


def _array_state(shape: tuple, dtype: bytes, data: bytes, fortran: bool = False) -> bytes:
    return b"(" + _p(1) + _p(shape) + dtype + _p(fortran) + data + b"t"


def _pickle(*ops: bytes) -> bytes:
    return b"\x80\x05" + b"".join(ops) + b"."


# The reproducers of the defects this module fixes (what plain `pickle.loads` does with each, under 3 GiB).
REPRODUCERS = {
    # dtype('O') with flags 0, then scalar(dtype, 8 bytes): numpy takes the bytes as a PyObject* (SIGSEGV)
    "object_scalar": _pickle(_global("numpy.core.multiarray", "scalar"), b"(", BAD_OBJ, _p(b"A" * 8), b"tR"),
    # ndarray((0,)) + BUILD of a 10**6-object state holding one object: __setstate__ reads past the list
    "ndarray_short_list": _pickle(_global("numpy", "ndarray"), _p(((0,),)), b"R",
                                  _array_state((10**6,), OBJ, _p([1])), b"b"),  # fmt: skip
    "reconstruct_short_list": _pickle(_reconstruct(_array_state((10**6,), OBJ, _p([1])))),
    # 144 bytes, np.ndarray((2**27,), 'O'): 1 GiB allocated and zeroed
    "gigabyte_object_array": _pickle(_global("numpy", "ndarray"), _p(((2**27,), "O")), b"R"),
    # the C unpickler sizes its memo by the largest index: 16 GiB zero-filled for 7 bytes
    "long_binput": b"\x80\x02]r\x00\x00\x00\x40.",
    "put": b"\x80\x02]p1073741824\n.",
}

_CHILD = """
import os, resource, sys, time
if "libasan" not in os.environ.get("LD_PRELOAD", ""):  # (ASan's shadow needs terabytes of address space;
    resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))  # its max_allocation_size_mb bounds it there)
import pickle
from mojito.safe_pickle import loads, read_pickle_file
data = sys.stdin.buffer.read()
t = time.perf_counter()
try:
    if sys.argv[1] == "plain":
        pickle.loads(data)
    elif sys.argv[1] == "file":
        read_pickle_file(data.decode(), allowed={}, what="bomb", max_bytes=64 << 20)
    elif sys.argv[1] == "cache":  # with the stand-ins of the metric-cache reader
        from mojito.scoring.metric_cache.unpickle import cache_globals
        loads(data, allowed=cache_globals(), what="reproducer", max_bytes=64 << 20)
    else:
        loads(data, allowed={}, what="reproducer", max_bytes=64 << 20)
except ValueError as err:  # (MemoryError is no ValueError: it fails the test)
    print("ValueError", round(time.perf_counter() - t, 3), err)
    sys.exit(0)
print("loaded")
"""


def _child(data: bytes, mode: str = "safe", timeout: float = 20.0) -> subprocess.CompletedProcess:
    """Runs one load in a fresh interpreter limited to 3 GiB of address space."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(P.__file__).parents[1]),
                                                        os.environ.get("PYTHONPATH", "")])}  # fmt: skip
    env.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-c", _CHILD, mode], input=data, capture_output=True, timeout=timeout,
                          env=env)  # fmt: skip


REFUSALS = {"object_scalar": b"scalar of dtype object", "ndarray_short_list": b"refusing to call numpy.ndarray",
            "reconstruct_short_list": b"one object per element", "long_binput": b"memo index past its offset",
            "gigabyte_object_array": b"refusing to call numpy.ndarray", "put": b"memo index past its offset"}


@pytest.mark.parametrize("name", sorted(REPRODUCERS))
def test_reproducers_end_as_value_errors_in_a_limited_process(name: str) -> None:
    """Each refused by the check meant for it (not by a MemoryError the limit provoked), at once."""
    proc = _child(REPRODUCERS[name])
    assert proc.returncode == 0 and proc.stdout.startswith(b"ValueError"), (proc.returncode, proc.stdout,
                                                                            proc.stderr[-2000:])  # fmt: skip
    assert REFUSALS[name] in proc.stdout and b"MemoryError" not in proc.stdout, proc.stdout
    assert float(proc.stdout.split()[1]) < 1.0


@pytest.mark.parametrize("name", ["object_scalar", "ndarray_short_list", "gigabyte_object_array", "long_binput"])
def test_reproducers_do_harm_through_plain_pickle(name: str) -> None:
    """The control: the same bytes through `pickle.loads` crash, run out of memory or build what they ask for."""
    proc = _child(REPRODUCERS[name], "plain")
    assert proc.returncode != 0 or proc.stdout.startswith(b"loaded"), proc.stdout


def test_an_lzma_bomb_is_refused_at_the_cap(tmp_path: Path) -> None:
    """2.5 GiB of zeros in 400 KB (xz streams may follow each other): refused once 64 MiB came out."""
    bomb = tmp_path / "bomb.pkl"
    bomb.write_bytes(lzma.compress(b"\0" * (8 << 20), preset=0) * 320)
    assert bomb.stat().st_size < 1 << 20
    proc = _child(str(bomb).encode(), "file")
    assert proc.returncode == 0 and b"decompresses to more than" in proc.stdout, (proc.stdout, proc.stderr[-2000:])
    assert float(proc.stdout.split()[1]) < 5.0


# -- refusals ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("module,name", [("os", "system"), ("builtins", "eval"), ("subprocess", "Popen"),
                                         ("numpy", "load"), ("torch", "load"), ("builtins", "getattr"),
                                         ("posix", "system"), ("numpy.core.multiarray", "fromstring"),
                                         ("pickle", "loads"), ("copyreg", "_reconstructor")])  # fmt: skip
def test_a_global_outside_the_allow_list_is_refused_without_running(tmp_path: Path, module: str, name: str) -> None:
    marker = tmp_path / "ran"
    arg = _p((f"touch {marker}",))
    for data in (_pickle(_global(module, name), arg, b"R"),  # STACK_GLOBAL
                 b"\x80\x02c" + f"{module}\n{name}\n".encode() + arg + b"R.",  # GLOBAL
                 b"\x80\x02(" + _p(f"touch {marker}") + f"i{module}\n{name}\n".encode() + b"."):  # INST
        with pytest.raises(UnsafePickleError, match=f"refusing to construct {module}.{name}"):
            _load(data, allowed={("collections", "OrderedDict"): collections.OrderedDict})
    assert not marker.exists()


def test_the_allow_list_cannot_replace_numpy_builders() -> None:
    with pytest.raises(TypeError, match="builds"):
        _load(_pickle(_p(1)), allowed={("numpy", "dtype"): np.dtype})


@pytest.mark.parametrize("data,match", [
    (_pickle(_reconstruct(None)), "never got its BUILD state"),
    (_pickle(_global("numpy", "dtype"), _p(("f8", False, True)), b"R"), "never got its BUILD state"),
    (_pickle(F8, _p((3, "<", None, None, None, -1, -1, 0)), b"b"), "BUILD state twice"),
    (_pickle(_frombuffer(b"\0" * 8, F8, (1,)), _p((1, (1,))), b"b"), "takes none"),
    (_pickle(_reconstruct(_array_state((2,), OBJ, _p([1, 2]))), _p((1,)), b"b"), "twice"),
    (_pickle(_reconstruct(_array_state((3,), F8, _p(b"\0" * 16)))), "not the 24 bytes"),
    (_pickle(_reconstruct(_array_state((2,), OBJ, _p(b"\0" * 16)))), "one object per element"),
    (_pickle(_reconstruct(_array_state((-1,), F8, _p(b"")))), "shape"),
    (_pickle(_reconstruct(_array_state((True,), F8, _p(b"\0" * 8)))), "shape"),
    (_pickle(_reconstruct(_array_state((1,) * 33, F8, _p(b"\0" * 8)))), "shape"),
    (_pickle(_reconstruct(_array_state((1,), F8, _p(b"\0" * 8), 1))), "Fortran flag"),
    (_pickle(_frombuffer(b"", F8, (2**40,))), "shape"),
    (_pickle(_frombuffer(b"\0" * 8, F8, (2,))), "not the 16 bytes"),
    (_pickle(_frombuffer(b"\0" * 8, OBJ, (1,))), "_frombuffer of dtype object"),
    (_pickle(_frombuffer(b"\0" * 8, F8, (1,), "K")), "order"),
    (_pickle(_reconstruct(None), b"2", _array_state((1,), F8, _p(b"\0" * 8)), b"b"), "before its BUILD state"),  # DUP
    (_pickle(_reconstruct(None), b"r2\x00\x00\x00j2\x00\x00\x00", _array_state((1,), F8, _p(b"\0" * 8)), b"b"),
     "before its BUILD"),  # a memo copy
    (_pickle(b"}", _global("numpy", "dtype"), _p(("f8", False, True)), b"R", _p(1), b"s"), "before its BUILD"),
    (_pickle(_global("numpy.core.multiarray", "scalar"), b"(", OBJ, _p(b"A" * 8), b"tR"), "scalar of dtype object"),
    (_pickle(_global("numpy.core.multiarray", "scalar"), b"(", F8, _p(b"A" * 7), b"tR"), "not 8 bytes"),
    (_pickle(_global("numpy.core.multiarray", "scalar"), b"(", _p("f8"), _p(b"A" * 8), b"tR"), "expected a numpy"),
    (_pickle(_global("numpy.core.multiarray", "_reconstruct"), _p((1, (0,), b"b")), b"R"), "not of numpy.ndarray"),
    (_pickle(_dtype_ops("M8", (4, "<", None, None, None, -1, -1, 0, (None, (b"s", 1, 1, 1))))), "state"),
    (_pickle(_dtype_ops("V4", (3, "|", None, None, None, 4, 1, 0))), "refusing numpy dtype 'V4'"),
    (_pickle(_dtype_ops("U0", (3, "<", None, None, None, 0, 4, 8))), "refusing numpy dtype 'U0'"),
    (_pickle(_dtype_ops("f8", (3, "|", None, None, None, -1, -1, 0))), "byte order"),
    (_pickle(_dtype_ops("U2", (3, "<", None, None, None, 12, 4, 8))), "size 12"),
    (_pickle(_dtype_ops("f8", (3, "<", ("f8", (2,)), None, None, -1, -1, 0))), "state"),
    (b"\x80\x01N.", "protocol 2 to 5"),
    (b"N.", "protocol 2 to 5"),
    (b"\x80\x05N.N", "after the STOP"),
    (b"\x80\x05N", "truncated"),
    (b"\x80\x05\xffN.", "invalid opcode"),
    (b"\x80\x05(I1\nI2\nP0\n.", "PERSID refused"),
    (b"\x80\x05\x82\x01.", "EXT1 refused"),
    (pickle.dumps(pickle.PickleBuffer(b"abc"), protocol=5, buffer_callback=lambda b: False), "NEXT_BUFFER"),
])  # fmt: skip
def test_malformed_numpy_state_and_streams_are_refused(data: bytes, match: str) -> None:
    with pytest.raises(UnsafePickleError, match=match):
        _load(data)


def _scalar(dtype_ops: bytes, data: bytes) -> bytes:
    return _global("numpy.core.multiarray", "scalar") + b"(" + dtype_ops + _p(data) + b"tR"


_F4 = _dtype_ops("f4", (3, "<", None, None, None, -1, -1, 0))


_INT_AND_FLOAT = [f"{o}{d}" for d in "i1 u1 i2 u2 i4 u4 i8 u8 f2 f4 f8".split()
                  for o in (("|",) if d in ("i1", "u1") else ("<", ">"))]  # fmt: skip


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_scalars_of_one_memoised_dtype_are_bit_identical(protocol: int) -> None:
    """Hundreds of scalars sharing one pickled dtype (the struct-unpacked path of each integer and float dtype,
    NaN payloads, infinities, signed zeros and subnormals through numpy's) are numpy's own, bit for bit."""
    rng = np.random.default_rng(7)
    special = [0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, 1e-45, 6e-8]
    for key in _INT_AND_FLOAT:
        dt = np.dtype(key)
        raw = [rng.bytes(dt.itemsize) for _ in range(300)]
        if dt.kind == "f":
            signalling = {2: 0x7C01, 4: 0x7F800001, 8: 0x7FF0000000000001}[dt.itemsize]  # a NaN, quiet bit clear
            nan = np.array(signalling, f"{dt.byteorder}u{dt.itemsize}").tobytes()
            raw += [np.array(v).astype(dt).tobytes() for v in special] + [nan, b"\xff" * dt.itemsize]
        value = [np.frombuffer(b, dt)[0] for b in raw]
        data = pickle.dumps(value, protocol=protocol)
        assert data.count(b"dtype") == 1  # one dtype object, memoised
        _same(_load(data), pickle.loads(data))


@pytest.mark.parametrize("data,match", [
    (_pickle(_scalar(_F4, b"A" * 8)), "not 4 bytes"),
    (_pickle(_scalar(F8, b"A" * 9)), "not 8 bytes"),
    (_pickle(F8, b"q\x64", _scalar(b"h\x64", b"A" * 8), b"0", _scalar(b"h\x64", b"A" * 7)), "not 8 bytes"),
    (_pickle(F8, b"q\x64", _scalar(b"h\x64", b"A" * 8), b"0", _global("numpy.core.multiarray", "scalar"), b"(h\x64",
             _bytearray(b"A" * 8), b"tR"), "not 8 bytes"),  # a bytearray, not bytes
    (_pickle(_global("numpy.core.multiarray", "scalar"), b"(", F8, b"tR"), "not 8 bytes"),
    (_pickle(_global("numpy.core.multiarray", "scalar"), b"(", F8, _p(b"A" * 8), _p(1), b"tR"), "not 8 bytes"),
    (_pickle(_scalar(_global("numpy", "dtype") + _p(("f8", False, True)) + b"R", b"A" * 8)), "BUILD state"),
    (_pickle(_global("numpy", "dtype"), _p(("f8", False, True)), b"Rq\x64", _scalar(b"h\x64", b"A" * 8), b"0h\x64",
             _p((3, "<", None, None, None, -1, -1, 0)), b"b"), "BUILD state"),  # its BUILD after the scalar
    (_pickle(F8, b"q\x64", _scalar(b"h\x64", b"A" * 8), b"0h\x64", _p((3, "<", None, None, None, -1, -1, 0)), b"b"),
     "BUILD state twice"),  # a used dtype cannot change
    (_pickle(_scalar(OBJ, b"A" * 8)), "scalar of dtype object"),
    (_pickle(_frombuffer(b"\0" * 8, _global("numpy", "dtype") + _p(("f8", False, True)) + b"R", (1,))),
     "BUILD state"),
    (_pickle(_frombuffer(b"\0" * 8, F8, (True,))), "shape"),
    (_pickle(_frombuffer(b"\0" * 8, F8, (-1,))), "shape"),
    (_pickle(_frombuffer(b"\0" * 8, F8, (1.0,))), "shape"),
    (_pickle(_frombuffer(b"\0" * 8, F8, [1])), "shape"),
    (_pickle(_frombuffer(b"\0" * 24, F8, (2,))), "not the 16 bytes"),
    (_pickle(_global("numpy.core.numeric", "_frombuffer"), b"(", _p("\0" * 8), F8, _p((1,)), _p("C"), b"tR"),
     "not the 8 bytes"),  # a str buffer
])  # fmt: skip
def test_scalars_and_1d_arrays_of_a_built_dtype_keep_every_check(data: bytes, match: str) -> None:
    with pytest.raises(UnsafePickleError, match=match):
        _load(data)


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_1d_arrays_of_every_dtype_round_trip(protocol: int) -> None:
    value = [a.reshape(-1).copy() for a in _arrays()[::8]] + [np.arange(5, dtype=">f8"), np.arange(7, dtype="<i2")]
    data = pickle.dumps(value, protocol=protocol)
    _same(_load(data), pickle.loads(data))


def test_cycles_load_as_pickle_does_and_an_array_in_itself_is_refused() -> None:
    cycle = ([], np.arange(3.0))
    cycle[0].append(cycle)  # a tuple that holds an array and reaches itself
    loaded = _load(pickle.dumps(cycle, protocol=5))
    assert loaded[0][0] is loaded and type(loaded[1]) is np.ndarray
    selfish = np.empty(1, dtype=object)
    selfish[0] = selfish  # its BUILD state holds the array still waiting for it
    with pytest.raises(UnsafePickleError, match="used before its BUILD state"):
        _load(pickle.dumps(selfish, protocol=5))
    with pytest.raises(ValueError, match="unhashable"):  # an array as a dict key
        _load(_pickle(b"}", _frombuffer(b"\0" * 8, F8, (1,)), _p(1), b"s"))


def test_arrays_inside_the_callers_stand_ins_are_real_arrays() -> None:
    """Stand-ins as the readers use them: REDUCE arguments in __slots__, a NEWOBJ + BUILD __dict__, records that
    are dict / list subclasses; the arrays in them are real arrays after the load."""
    value = (_Slots(np.arange(2), [np.float32(1)]), _Attrs(np.arange(3.0)), _Record(a=np.int8(5)),
             collections.OrderedDict(b=np.arange(2)))  # fmt: skip
    allowed = {(c.__module__, c.__qualname__): c for c in (_Slots, _Attrs, _Record)}
    allowed[("collections", "OrderedDict")] = collections.OrderedDict
    for protocol in PROTOCOLS:
        slots, attrs, record, ordered = _load(pickle.dumps(value, protocol=protocol), allowed)
        _same(list(slots.args), [np.arange(2), [np.float32(1)]])
        _same(attrs.__dict__, {"poses": np.arange(3.0)})
        assert type(record) is _Record and type(record["a"]) is np.int8
        assert type(ordered) is collections.OrderedDict and type(ordered["b"]) is np.ndarray


def test_a_pickle_cannot_change_an_allowed_class_or_function_for_later_loads() -> None:
    """BUILD aimed at a global would set its attributes (a cache reader would keep a `SemanticMapLayer.value` so
    set for every later file): refused before anything is set."""
    allowed = {(c.__module__, c.__qualname__): c for c in (_Slots, _Attrs)}
    allowed[("helpers", "parse")] = _parse
    cls = _global(_Slots.__module__, "_Slots")
    attacks = [cls + _p((None, {"value": 5})) + b"b", cls + _p((None, {"__name__": "Other"})) + b"b",
               _global("helpers", "parse") + _p({"x": 1}) + b"b",
               _global("helpers", "parse") + _p((None, {"__defaults__": (1,)})) + b"b",
               _global("numpy.core.multiarray", "scalar") + _p({"x": 1}) + b"b"]  # fmt: skip
    for attack in attacks:
        with pytest.raises(UnsafePickleError, match="BUILD aimed at .*a global"):
            _load(_pickle(attack, b"0", cls, _p((7,)), b"R"), allowed)
    assert "value" not in vars(_Slots) and _Slots.__name__ == "_Slots" and _parse.__dict__ == {}
    assert _parse.__defaults__ is None
    assert _load(_pickle(cls, _p((7,)), b"R"), allowed).args == (7,)


def _parse(data: bytes) -> bytes:
    return data


class _Slots:
    __slots__ = ("args",)

    def __init__(self, *args) -> None:
        self.args = args

    def __reduce__(self):
        return _Slots, self.args


class _Attrs:
    def __init__(self, poses) -> None:
        self.poses = poses


class _Record(dict):
    __slots__ = ()
    __setstate__ = dict.update


# -- bounds -----------------------------------------------------------------------------------------------


def test_the_array_budget_counts_every_array_built() -> None:
    """`max_bytes` bounds the arrays too: memo references can make many arrays of one buffer or one list."""
    call = _global("numpy.core.numeric", "_frombuffer") + b"(h\xc8" + F8 + _p((128,)) + _p("C") + b"tR"
    buffers = _pickle(b"(", _bytearray(bytes(1024)), b"q\xc8", b"0", call * 64, b"l")  # 64 arrays of one KiB
    with pytest.raises(UnsafePickleError, match="would hold more than 16384 bytes"):
        _load(buffers, max_bytes=16384)
    assert len(_load(buffers, max_bytes=1 << 17)) == 64
    array = _reconstruct(_array_state((1000,), OBJ, b"h\xc9"))
    objects = _pickle(b"(", _p([None] * 1000), b"q\xc9", b"0", array * 8, b"l")  # 8 arrays of 1000 pointers
    with pytest.raises(UnsafePickleError, match="would hold more than 32768 bytes"):
        _load(objects, max_bytes=32768)
    assert [a.shape for a in _load(objects, max_bytes=1 << 17)] == [(1000,)] * 8
    with pytest.raises(UnsafePickleError, match="more than the 100 allowed"):
        _load(pickle.dumps(list(range(100)), protocol=5), max_bytes=100)


def test_deep_tuples_and_object_arrays_are_refused_deep_lists_load() -> None:
    tuples = b"\x80\x05" + b"(" * 5000 + b"t" * 5000 + b"."
    with pytest.raises(UnsafePickleError, match="deeper than 20 levels"):
        _load(tuples, max_depth=20)
    nested = np.empty(1, dtype=object)
    for _ in range(30):  # object arrays, each the one element of the next
        outer = np.empty(1, dtype=object)
        outer[0], nested = nested, outer
    with pytest.raises(UnsafePickleError, match="object arrays nested deeper than 20 levels"):
        _load(pickle.dumps(nested, protocol=5), max_depth=20)
    assert _load(pickle.dumps(nested, protocol=5))[0][0].shape == (1,)
    deep = b"\x80\x05" + b"]" * 100_000 + b"a" * 99_999 + b"."  # 10**5 lists, each in the previous one
    value = _load(deep)
    for _ in range(10):
        (value,) = value
    assert _load(pickle.dumps([[[[np.arange(2)]]]], protocol=5), max_depth=4)[0][0][0][0].shape == (2,)


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_every_truncation_is_a_value_error(protocol: int) -> None:
    data = pickle.dumps({"a": [np.arange(3.0), np.float32(1)], "b": _objects()[:3], "c": "text"}, protocol=protocol)
    for n in range(len(data)):
        with pytest.raises(ValueError):
            _load(data[:n])


# -- files ------------------------------------------------------------------------------------------------


def test_files_plain_and_compressed(tmp_path: Path) -> None:
    value = {"a": np.arange(1000.0), "b": ["x"] * 3}
    raw = pickle.dumps(value, protocol=5)
    for name, blob in {"plain": raw, "xz": lzma.compress(raw, preset=0), "gz": gzip.compress(raw),
                       "bz2": bz2.compress(raw)}.items():  # fmt: skip
        f = tmp_path / f"{name}.pkl"
        f.write_bytes(blob)
        _same(read_pickle_file(f, allowed={}, what="log", max_bytes=1 << 20), value)
        with pytest.raises(UnsafePickleError, match="more than the 4000"):  # the content (or the file) past the cap
            read_pickle_file(f, allowed={}, what="log", max_bytes=4000)
        f.write_bytes(blob[: len(blob) // 2])
        with pytest.raises(ValueError, match=f"{f} \\(log\\)"):
            read_pickle_file(f, allowed={}, what="log", max_bytes=1 << 20)
    for name, pack in {"xz": lzma.compress, "gz": gzip.compress, "bz2": bz2.compress}.items():
        f = tmp_path / f"zeros.{name}"
        f.write_bytes(pack(b"\0" * (3 << 20)))
        with pytest.raises(UnsafePickleError, match="decompresses to more than the 1048576 bytes"):
            read_pickle_file(f, allowed={}, what="log", max_bytes=1 << 20)
        f.write_bytes(pack(raw)[:12] + b"\xff" * 64)
        with pytest.raises(ValueError):
            read_pickle_file(f, allowed={}, what="log", max_bytes=1 << 20)
    with pytest.raises(FileNotFoundError):  # not a property of the bytes: the caller reports it
        read_pickle_file(tmp_path / "missing.pkl", allowed={}, what="log", max_bytes=1 << 20)


def test_xz_files_read_as_lzmafile_reads_them(tmp_path: Path) -> None:
    """One stream is read in one call; streams one after another, trailing bytes, truncation and damage are
    left to LZMAFile (the same bytes, or its error)."""
    raw = pickle.dumps({"a": np.arange(500.0)}, protocol=5)
    one = lzma.compress(raw, preset=0)
    f = tmp_path / "c.pkl"
    damaged = one[:40] + b"\xff" * 40 + one[80:]
    for blob in (one, one + lzma.compress(b"", preset=0), one + b"\0" * 8, one + b"junk", one[:-3], damaged):
        f.write_bytes(blob)
        with open(f, "rb") as fh:
            try:
                expected = P._read_capped(lzma.LZMAFile(fh), 1 << 20)
            except (lzma.LZMAError, EOFError) as err:
                expected = type(err)
        with open(f, "rb") as fh:
            try:
                got = P._read_xz(fh, 1 << 20)
            except (lzma.LZMAError, EOFError) as err:
                got = type(err)
        assert got == expected, blob[-8:]
    f.write_bytes(one)
    with pytest.raises(UnsafePickleError, match=f"more than the {len(raw) - 1} bytes"):
        read_pickle_file(f, allowed={}, what="log", max_bytes=len(raw) - 1)
    assert type(read_pickle_file(f, allowed={}, what="log", max_bytes=len(raw))) is dict


def test_an_openscene_log_as_the_converter_writes_it(tmp_path: Path) -> None:
    """Frame dicts pickled with HIGHEST_PROTOCOL under numpy 1 (arrays through `numpy.core.numeric._frombuffer`,
    which today's log reader refuses), read with the log reader's allow-list."""
    rng = np.random.default_rng(0)
    frames = [{"token": f"{k:016x}", "timestamp": 1_620_000_000_000_000 + 500_000 * k, "roadblock_ids": ["17", "18"],
               "can_bus": rng.normal(size=18), "ego2global_translation": rng.normal(size=3), "ego2global": np.eye(4),
               "ego_dynamic_state": rng.normal(size=4).astype(np.float32), "driving_command": np.array([0, 1, 0, 0]),
               "traffic_lights": [(42, True), (43, False)], "sample_prev": None,
               "cams": {"CAM_F0": {"data_path": "a.jpg", "cam_intrinsic": np.eye(3), "distortion": np.zeros(5)}},
               "anns": collections.OrderedDict(gt_boxes=rng.normal(size=(3, 7)).astype(np.float32),
                                               gt_names=np.array(["vehicle", "pedestrian", "czone_sign"]),
                                               track_tokens=np.array(["a1", "b2", "c3"]), instance_tokens=["i"] * 3)}
              for k in range(6)]  # fmt: skip
    data = pickle.dumps(frames, protocol=pickle.HIGHEST_PROTOCOL)
    f = tmp_path / "log.pkl"
    f.write_bytes(_numpy1(data))
    assert b"numpy.core.numeric" in f.read_bytes()
    log = read_pickle_file(f, allowed={("collections", "OrderedDict"): collections.OrderedDict}, what="NAVSIM log",
                           max_bytes=256 << 20)  # fmt: skip
    _same(log, pickle.loads(data))
    assert log[0]["anns"]["gt_names"].dtype == np.dtype("<U10") and log[0]["anns"]["gt_names"].flags.writeable


# -- the official metric caches ---------------------------------------------------------------------------


def cache_allowed() -> dict:
    """What the metric-cache reader allows: its stand-ins for the nuPlan / NAVSIM classes, the WKB holder for
    shapely and a str for pathlib."""
    from mojito.scoring.metric_cache.unpickle import cache_globals

    return cache_globals()


def _same_scene(mine, ref) -> None:
    import dataclasses

    if dataclasses.is_dataclass(ref):
        for f in dataclasses.fields(ref):
            _same_scene(getattr(mine, f.name), getattr(ref, f.name))
    elif isinstance(ref, np.ndarray):
        assert (mine.dtype, mine.shape, mine.tobytes()) == (ref.dtype, ref.shape, ref.tobytes())
    else:
        assert mine == ref


class _TrustedUnpickler(pickle.Unpickler):
    """CPython's unpickler with numpy's own reconstructors and the cache reader's stand-ins: the reference for
    trusted files."""

    def find_class(self, module: str, name: str):
        with warnings.catch_warnings():  # (numpy 2 warns of the numpy 1 paths that v1.1 caches name)
            warnings.simplefilter("ignore", DeprecationWarning)
            return cache_allowed().get((module, name)) or super().find_class(module, name)


def test_official_caches_load_as_cpythons_unpickler_reads_them_and_give_their_scenes(shared: Path) -> None:
    """Every official cache: the object graph equals what CPython's unpickler builds from the same (trusted)
    file with numpy's own reconstructors, and the package's reader gives the scene converted from it."""
    from mojito.scoring import load_metric_cache
    from mojito.scoring.metric_cache.convert import scene_from_cache

    allowed = cache_allowed()
    files = sorted((shared / "navsim_vectors").glob("v[12]/*.pkl"))
    assert len(files) == 96
    for f in files:
        mine = read_pickle_file(f, allowed=allowed, what="NAVSIM metric cache", max_bytes=64 << 20)
        _same(mine, _TrustedUnpickler(io.BytesIO(lzma.decompress(f.read_bytes()))).load())
        _same_scene(scene_from_cache(mine, str(f)), load_metric_cache(f))


_FLIPS = """
import json, lzma, os, random, resource, sys, types
if "libasan" not in os.environ.get("LD_PRELOAD", ""):
    resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))
from mojito.scoring.metric_cache.unpickle import cache_globals
from mojito.safe_pickle import loads, read_pickle_file
allowed = cache_globals()
path, tmp = sys.argv[1], sys.argv[2]
packed = open(path, "rb").read()
raw = lzma.decompress(packed)
rng, outcomes = random.Random(20261218), {}
for i in range(360):
    blob, where = bytearray(raw if i < 300 else packed), None
    for _ in range(1 + i % 3):
        p = rng.randrange(2, len(blob))
        blob[p] ^= rng.randrange(1, 256)
    try:
        if i < 300:
            loads(bytes(blob), allowed=allowed, what="flipped", max_bytes=64 << 20)
        else:
            open(tmp, "wb").write(blob)
            read_pickle_file(tmp, allowed=allowed, what="flipped", max_bytes=64 << 20)
        kind = "ok"
    except ValueError:
        kind = "ValueError"
    except Exception as err:
        kind = type(err).__name__
    outcomes[kind] = outcomes.get(kind, 0) + 1
print(json.dumps(outcomes))
"""


def test_bit_flips_of_a_cache_are_loaded_or_value_errors(shared: Path, tmp_path: Path) -> None:
    """360 seeded flips (1-3 bytes) of a real cache, 300 in the pickle and 60 in its xz stream, in a limited
    process: each loads or is a ValueError (no other exception, no crash)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(P.__file__).parents[1]),
                                                        os.environ.get("PYTHONPATH", "")])}  # fmt: skip
    cache_file = shared / "navsim_vectors" / "v2" / "vis_001.pkl"
    proc = subprocess.run([sys.executable, "-c", _FLIPS, str(cache_file), str(tmp_path / "f.pkl")],
                          capture_output=True, timeout=120, env=env)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    outcomes = json.loads(proc.stdout)
    assert set(outcomes) <= {"ok", "ValueError"} and sum(outcomes.values()) == 360, outcomes
    assert outcomes.get("ValueError", 0) > 100  # the flips did reach the checks


def test_error_types() -> None:
    assert issubclass(UnsafePickleError, ValueError) and issubclass(UnsafePickleError, pickle.UnpicklingError)
    with pytest.raises(ValueError, match="malformed pickle") as info:  # the machine's own error, chained
        _load(b"\x80\x05h\x07.")
    assert info.value.__cause__ is not None and not isinstance(info.value, UnsafePickleError)


# -- the C++ opcode scan against a Python reference --------------------------------------------------------


def _reference_scan(data: bytes) -> str | None:
    """The opcode scan in Python, from pickletools' table (what `mojito._core.scan_pickle` must agree with):
    the message of the first defect, or None."""
    sizes = {pickletools.TAKEN_FROM_ARGUMENT1: 1, pickletools.TAKEN_FROM_ARGUMENT4: 4,
             pickletools.TAKEN_FROM_ARGUMENT4U: 4, pickletools.TAKEN_FROM_ARGUMENT8U: 8}  # fmt: skip
    table = {ord(op.code): op for op in pickletools.opcodes}
    refused = {"PERSID", "BINPERSID", "EXT1", "EXT2", "EXT4", "NEXT_BUFFER", "READONLY_BUFFER"}
    if len(data) < 3 or data[0] != 0x80 or not 2 <= data[1] <= 5:
        return "not a pickle of protocol 2 to 5"
    i, n = 2, len(data)
    while i < n:
        op = table.get(data[i])
        if op is None:
            return f"invalid opcode {data[i]:#04x} at byte {i}"
        if op.name in refused:
            return f"opcode {op.name} refused"
        if op.name == "STOP":
            return None if i + 1 == n else f"{n - i - 1} bytes after the STOP opcode"
        if op.name == "LONG_BINPUT":
            if int.from_bytes(data[i + 1 : i + 5], "little") > i:
                return f"LONG_BINPUT at byte {i} names a memo index past its offset"
            i += 5
        elif op.arg is None or op.arg.n >= 0:
            i += 1 + (op.arg.n if op.arg else 0)
        elif op.arg.n == pickletools.UP_TO_NEWLINE:
            end = data.find(b"\n", i + 1)
            if end > 0 and op.arg.name == "stringnl_noescape_pair":
                end = data.find(b"\n", end + 1)
            if end < 0:
                break
            if op.name == "PUT" and not (data[i + 1 : end].isdigit() and int(data[i + 1 : end]) <= i):
                return f"PUT at byte {i} names a memo index past its offset"
            i = end + 1
        else:
            k = sizes[op.arg.n]
            if i + 1 + k > n:
                break
            i += 1 + k + int.from_bytes(data[i + 1 : i + 1 + k], "little")
    return "truncated (no STOP opcode)"


def _scan_agrees(data: bytes) -> None:
    from mojito import _core

    assert _core.scan_pickle(data) == _reference_scan(data), data[:80]


def test_the_scan_knows_every_opcode_as_pickletools_does() -> None:
    """Each of the 256 bytes as an opcode, followed by arguments of every shape: short, long, a newline, two,
    digits of a memo index below and past the offset, huge lengths."""
    tails = [b"", b".", b"\0", b"\0" * 8 + b".", b"1\n.", b"1\n2\n.", b"9999\n.", b"\n.", b"x\n.", b"\x01\0\0\0a.",
             b"\xff" * 8 + b".", b"\x02\0\0\0\0\0\0\0ab.", b"\x01a.", b"\x05\0\0\0.", b"12345678901234567890\n."]
    for protocol in (0, 1, 2, 3, 4, 5, 6):
        for code in range(256):
            for tail in tails:
                _scan_agrees(bytes([0x80, protocol, code]) + tail)
    _scan_agrees(b"")
    _scan_agrees(b"\x80")


def test_the_scan_agrees_on_real_mutated_and_truncated_pickles(shared: Path) -> None:
    """Every prefix of a few pickles, and 3000 seeded mutations (byte flips, insertions, deletions) of them and
    of an official cache."""
    import random

    rng = random.Random(7)
    samples = [pickle.dumps(v, protocol=p) for p in PROTOCOLS for v in (_arrays()[:6], _objects(), {"a": (1, 2.5)})]
    samples.append(lzma.decompress((shared / "navsim_vectors" / "v2" / "vis_001.pkl").read_bytes()))
    samples.append(b"\x80\x02]p1073741824\n.")
    for s in samples[:-2]:
        for n in range(0, len(s) + 1, max(1, len(s) // 200)):
            _scan_agrees(s[:n])
    for k in range(3000):
        blob = bytearray(samples[k % len(samples)])
        for _ in range(1 + k % 4):
            p = rng.randrange(len(blob))
            kind = rng.randrange(3)
            if kind == 0:
                blob[p] = rng.randrange(256)
            elif kind == 1:
                blob[p:p] = bytes([rng.choice(b"pr\n.0123456789\x8e\x96BXc(")])
            else:
                del blob[p]
        _scan_agrees(bytes(blob))


def test_the_scan_takes_bytes_only() -> None:
    from mojito import _core

    with pytest.raises(TypeError):
        _core.scan_pickle(bytearray(b"\x80\x05N."))  # mutable: it is read with the GIL released
    assert _load(bytearray(_pickle(_p(1)))) == 1  # (loads copies other buffers into bytes first)


def _in_itself() -> np.ndarray:
    a = np.empty(1, dtype=object)
    a[0] = [a]
    return a


def _object_array_chain(n: int) -> bytes:
    """n object arrays, each the one element of the next (memo indices from 32, clear of those `_p` puts)."""
    put, get = (lambda k: b"r" + struct.pack("<I", 32 + k)), (lambda k: b"j" + struct.pack("<I", 32 + k))
    ops = [OBJ, put(0), b"0", _reconstruct(_array_state((0,), get(0), _p([]))), put(1), b"0"]
    for k in range(1, n):  # the k+1-th array holds [the k-th]
        ops += [_reconstruct(_array_state((1,), get(0), b"]" + get(k) + b"a")), put(k + 1), b"0"]
    return _pickle(*ops, get(n))


_SCALAR = _global("numpy.core.multiarray", "scalar") + b"(" + F8 + _p(struct.pack("<d", 2.5)) + b"tR"

# The cases of this loader's own code paths (the scan, the machine, the scalars), each in its own process
HOSTILE = {
    "scalar_build": (_pickle(_SCALAR, _p((1, (10**6,), b"x" * 8, False, [1])), b"b"), b"takes none"),
    "scalar_build_dict": (_pickle(_SCALAR, _p({"real": 1}), b"b"), b"takes none"),
    "frombuffer_build": (_pickle(_frombuffer(b"\0" * 8, F8, (1,)), _array_state((10**6,), OBJ, _p([1])), b"b"),
                         b"takes none"),  # fmt: skip
    "second_build": (_pickle(_reconstruct(_array_state((1,), OBJ, _p([1]))), _array_state((10**6,), OBJ, _p([1])),
                             b"b"), b"twice"),  # fmt: skip
    "object_dtype_with_bytes": (_pickle(_reconstruct(_array_state((10**6,), OBJ, _p(b"\0" * 8)))),
                                b"one object per element"),  # fmt: skip
    "numeric_dtype_with_list": (_pickle(_reconstruct(_array_state((2,), F8, _p([1.0, 2.0])))), b"not the 16 bytes"),
    "dtype_in_result": (_pickle(b"]", F8, b"a"), b"loaded"),  # a complete np.dtype
    "dtype_in_a_set": (_pickle(b"\x8f(", F8, b"\x90"), b"loaded"),
    "dtype_waiting_in_a_set": (_pickle(b"\x8f(", _global("numpy", "dtype"), _p(("f8", False, True)), b"R\x90"),
                               b"before its BUILD state"),  # fmt: skip
    "stub_without_state_in_a_slot": (_pickle(_global("nuplan.common.actor_state.vehicle_parameters",
                                                     "VehicleParameters"), b"(", _reconstruct(None), b"tR"),
                                     b"before its BUILD state", "cache"),  # fmt: skip
    "object_array_in_itself_via_a_list": (pickle.dumps(_in_itself(), protocol=5), b"before its BUILD state"),
    "deep_tuples": (b"\x80\x05" + b"(" * 50_000 + b"t" * 50_000 + b".", b"deeper than"),
    # a 300,000-deep tuple as a dict key or set member: CPython's unpickler hashes it by C recursion (SIGSEGV)
    "deep_tuple_key": (b"\x80\x05}" + b")" + b"\x85" * 300_000 + b"Ns.", b"deeper than"),
    "deep_tuple_in_a_set": (b"\x80\x05\x8f(" + b")" + b"\x85" * 300_000 + b"\x90.", b"deeper than"),
    # 10**5 object arrays, each the one element of the next: numpy frees them by C recursion
    "object_array_chain": (_object_array_chain(100_000), b"object arrays nested deeper than"),
    # SETITEM on an array: CPython's unpickler runs `array[key] = value` on whatever is below
    "setitem_on_an_array": (_pickle(_frombuffer(b"\0" * 8, F8, (1,)), _p(0), _p(1.0), b"s"), b"not a dict"),
    "append_to_a_dict": (_pickle(b"}", _p(1), b"a"), b"not a list"),
    "huge_length": (b"\x80\x05\x8e" + b"\xff" * 8 + b".", b"truncated"),
    "huge_put": (b"\x80\x02]p" + b"9" * 10_000 + b"\n.", b"memo index past its offset"),
}


@pytest.mark.parametrize("name", sorted(HOSTILE))
def test_hostile_cases_of_the_scan_machine_and_scalars_in_a_limited_process(name: str) -> None:
    data, expected, *mode = HOSTILE[name]
    proc = _child(data, *mode)
    assert proc.returncode == 0 and expected in proc.stdout, (proc.returncode, proc.stdout, proc.stderr[-2000:])
    assert b"MemoryError" not in proc.stdout


def test_numpy_objects_take_no_build_and_complete_ones_are_values() -> None:
    for target in (_SCALAR, _frombuffer(b"\0" * 8, F8, (1,))):
        with pytest.raises(UnsafePickleError, match="takes none"):
            _load(_pickle(target, _p({"x": 1}), b"b"))
    value = _load(_pickle(b"]", _SCALAR, b"a", F8, b"a"))
    _same(value, [np.float64(2.5), np.dtype("f8")])
