"""Memory-safe restricted unpickling for every pickle mojito reads: NAVSIM metric caches, NAVSIM / OpenScene
logs, NAVSIM submissions.

A pickle is a program, and an allow-list of globals is not enough when an allowed class trusts its state:
numpy's `dtype.__setstate__`, `ndarray.__setstate__`, `scalar` and `_frombuffer` take flags, shapes and sizes
from the stream (an object dtype over 8 stream bytes makes numpy read a `PyObject*` from them). Here numpy's
pickle globals (numpy 1 `numpy.core.*` and numpy 2 `numpy._core.*` paths, `numpy.dtype`, `numpy.ndarray`) map
to this module's builders, which check the state from primitives (a dtype from a closed set of descr strings,
the shape, the byte count, the order) and build each array with `np.frombuffer(...).reshape(...).copy()`.
While the pickle runs it holds inert stubs for dtypes and arrays, and numpy scalars themselves (whose
`__setstate__`, numpy.generic's, ignores any state: a test holds numpy to that), so no BUILD opcode reaches a
numpy `__setstate__` that reads its state; then one pass over the result (which does not look into exact
numpy scalars: they hold no object) swaps each stub for its array or dtype and refuses one that never got its
state. An integer or float scalar is its type of the struct-unpacked bytes (bit for bit; a NaN through numpy).
The opcode scan and that pass run in C++ (`mojito._core.scan_pickle`, `swap_stubs`); their rules are stated
here.

Bounds, checked before what they guard is allocated: the input (and decompressed) size, the bytes of all
arrays one load builds, the nesting depth, the memo indices (CPython's C unpickler, before gh-115952,
zero-fills a memo table sized by the largest PUT index: 7 bytes can ask for gigabytes). Every failure is a
ValueError: `UnsafePickleError` for what these checks refuse, a chained ValueError for the rest.

About 450 lines in one file: the builders, the loader and the post-pass check one another's assumptions, and
a reader of a security boundary should see all of it at once.
"""

from __future__ import annotations

import bz2
import functools
import gc
import gzip
import io
import lzma
import pickle
import struct
import sys
import types
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, BinaryIO, NoReturn

import numpy as np

from mojito import _core

__all__ = ["MAX_DEPTH", "UnsafePickleError", "loads", "read_pickle_file"]

MAX_DEPTH = 100  # containers within containers (an official metric cache: 10)
_MAX_NDIM = 32  # numpy 1's limit
_MAX_STR = 1 << 20  # characters of a 'U' element, bytes of an 'S' element
_NUMERIC = frozenset("b1 i1 i2 i4 i8 u1 u2 u4 u8 f2 f4 f8 c8 c16".split())
_ABSENT = object()  # an attribute a global did not have
# numeric dtypes whose scalar is `dtype.type` of the struct-unpacked value, bit for bit (a float's NaN excepted)
_UNPACK = {f"{o}{d}": struct.Struct(("<" if o == "|" else o) + c).unpack
           for d, c in zip("i1 u1 i2 u2 i4 u4 i8 u8 f2 f4 f8".split(), "bBhHiIqQefd")
           for o in (("|",) if d in ("i1", "u1") else ("<", ">"))}  # fmt: skip
# the scalar types a load can return (float64 first: the swap tries them in turn); they hold no other object
_SCALARS = (np.float64, *sorted({np.dtype(d).type for d in _NUMERIC} - {np.float64}, key=str), np.str_, np.bytes_)


class UnsafePickleError(pickle.UnpicklingError, ValueError):
    """A pickle refused here: a global outside the allow-list, numpy state failing its checks, a malformed
    opcode stream, an input past a bound."""


def _show(x: Any) -> str:
    """A value from the stream, briefly, for an error message (never a deep or huge repr)."""
    small = type(x) in (str, bytes, bool, float, type(None)) or (type(x) is int and abs(x) < 1 << 64)
    if small or (type(x) is tuple and len(x) <= _MAX_NDIM and all(type(v) is int and abs(v) < 1 << 64 for v in x)):
        return repr(x[:40] if type(x) in (str, bytes) else x)
    return f"a {type(x).__name__}" + (f" of length {len(x)}" if type(x) in (tuple, list) else "")


def _dtype(descr: str, order: Any, elsize: Any) -> np.dtype:
    """The dtype numpy's `dtype.__reduce__` describes by descr, byte order and elsize, from a closed set: bool,
    (u)int8-64, float16-64, complex64/128, fixed-length str and bytes, object."""
    n = descr[1:]
    if descr in _NUMERIC or descr == "O8":
        want = -1
    elif descr[:1] in ("U", "S") and len(n) < 8 and n.isascii() and n.isdigit() and 0 < int(n) <= _MAX_STR:
        want = int(n) * (4 if descr[0] == "U" else 1)
    else:
        raise UnsafePickleError(f"refusing numpy dtype {_show(descr)} (not bool, int, float, complex, str, bytes "
                                "or object)")  # fmt: skip
    orders = ("|",) if descr in ("b1", "i1", "u1", "O8") or descr[0] == "S" else ("<", ">")
    if order not in orders or type(elsize) is not int or elsize != want:
        raise UnsafePickleError(f"numpy dtype {descr} with byte order {_show(order)} and size {_show(elsize)}")
    return np.dtype(order + descr)


class _Stub:
    """What the running pickle holds instead of a numpy object; `value` is that object once it is known."""

    __slots__ = ("value",)
    __hash__ = None  # type: ignore[assignment]  # so no stub hides in a dict key or a set

    def __init__(self, value: Any = None) -> None:
        self.value = value

    def __setstate__(self, state: Any) -> None:
        raise UnsafePickleError("BUILD state given to a numpy array or scalar that takes none")


class _DTypeStub(_Stub):
    """`numpy.dtype(descr, align, copy)`, known at its BUILD `(3, order, None, None, None, elsize, ...)`;
    `fast` is then, for an integer or float dtype, (itemsize, struct unpack of its bytes, scalar type)."""

    __slots__ = ("descr", "fast")

    def __init__(self, descr: str) -> None:
        super().__init__()
        self.descr = descr
        self.fast: tuple[int, Any, type] | None = None

    def __setstate__(self, state: Any) -> None:
        if self.value is not None:
            raise UnsafePickleError("a numpy dtype got BUILD state twice")
        if not (type(state) is tuple and len(state) == 8 and type(state[0]) is int and state[0] == 3
                and state[2] is None and state[3] is None and state[4] is None):  # fmt: skip
            raise UnsafePickleError(f"numpy dtype state {_show(state)} is not (3, order, None, None, None, ...)")
        self.value = dt = _dtype(self.descr, state[1], state[5])
        unpack = _UNPACK.get(dt.str)
        self.fast = None if unpack is None else (dt.itemsize, unpack, dt.type)


class _ArrayStub(_Stub):
    """`_reconstruct(ndarray, ...)` + BUILD `(1, shape, dtype, fortran, data)`: a numeric or empty object array
    is built at BUILD, any other object array once the load is over (its objects may be stubs)."""

    __slots__ = ("loader", "objects")

    def __init__(self, loader: _Loader) -> None:
        self.value = None
        self.loader: _Loader | None = loader
        self.objects: tuple | None = None  # (objects, shape, fortran)

    def __setstate__(self, state: Any) -> None:
        if self.value is not None or self.objects is not None or self.loader is None:
            raise UnsafePickleError("a numpy array got BUILD state twice")
        if not (type(state) is tuple and len(state) == 5 and type(state[0]) is int and state[0] == 1):
            raise UnsafePickleError(f"numpy array state {_show(state)} is not (1, shape, dtype, fortran, data)")
        _, shape, dtype, fortran, data = state
        dt = _built_dtype(dtype)
        if type(fortran) is not bool:
            raise UnsafePickleError(f"numpy array state has the Fortran flag {_show(fortran)}")
        if not dt.hasobject:  # in native byte order, as numpy's own __setstate__ makes it
            self.value = self.loader.array(data, dt, shape, fortran).astype(dt.newbyteorder("="), copy=False)
            return
        count = self.loader.count(shape)
        if type(data) is not list or len(data) != count:
            raise UnsafePickleError(f"an object array state does not hold one object per element (shape "
                                    f"{_show(shape)}, {_show(data)})")  # fmt: skip
        self.loader.charge(8 * count)  # a pointer per element
        if count:
            self.objects = (tuple(data), shape, fortran)  # (a copy: later opcodes may change the list)
        else:  # (as a v2 cache's 80 are)
            self.value = np.empty(shape, dtype=object, order="F" if fortran else "C")

    def finish(self, items: list) -> np.ndarray:
        """The object array, from its objects (in C order) with their stubs swapped: called by the swap."""
        _, shape, fortran = self.objects  # type: ignore[misc]
        flat = np.fromiter(items, dtype=object, count=len(items))
        self.value, self.objects = flat.reshape(shape).copy(order="F" if fortran else "C"), None
        return self.value

    def release(self) -> None:
        """Drops what this stub refers to (before the references to the stubs are counted)."""
        self.loader = self.objects = None


def _built_dtype(x: Any) -> np.dtype:
    if type(x) is not _DTypeStub or x.value is None:
        raise UnsafePickleError(f"expected a numpy dtype with its BUILD state, got {_show(x)}")
    return x.value


def _ndarray(*args: Any) -> NoReturn:
    """`numpy.ndarray`: only ever an argument of `_reconstruct` (numpy never pickles a call to it)."""
    raise UnsafePickleError("refusing to call numpy.ndarray (numpy pickles arrays through _reconstruct)")


def _bytes(*args: Any) -> bytes:
    """`_codecs.encode(text, 'latin1')` and `builtins.bytes()`: how protocol 2 spells bytes."""
    if not args:
        return b""
    if len(args) != 2 or type(args[0]) is not str or args[1] not in ("latin1", "latin-1"):
        raise UnsafePickleError("_codecs.encode and bytes are allowed only as (str, 'latin1') and ()")
    return args[0].encode("latin-1")


class _Unpickler(pickle.Unpickler):
    """The C unpickler, with `find_class` limited to a table."""

    def __init__(self, file: BinaryIO, table: Mapping[tuple[str, str], Any]) -> None:
        super().__init__(file)
        self._table = table

    def find_class(self, module: str, name: str) -> Any:
        try:
            return self._table[(module, name)]
        except KeyError:
            raise UnsafePickleError(f"refusing to construct {module}.{name} (a pickle is code; only what these "
                                    "files hold is allowed)") from None  # fmt: skip


class _Loader:
    """One load: the numpy builders with this load's array budget, the stubs they made, the swap pass."""

    def __init__(self, limit: int, max_depth: int) -> None:
        self.limit, self.left, self.max_depth = limit, limit, max_depth
        self.stubs: list[_Stub] = []  # those of dtypes, scalars and _frombuffer arrays
        self.arrays: list[_ArrayStub] = []  # those of _reconstruct arrays (which refer to others)
        self.layouts: dict[type, tuple[tuple[str, ...], bool]] = {}  # of the allowed classes

    def table(self, allowed: Mapping[tuple[str, str], Any]) -> dict[tuple[str, str], Any]:
        """`allowed` plus this load's numpy builders (and protocol 2's spelling of bytes); notes the layouts of
        the allowed classes, whose instances the swap walks."""
        own = {("numpy", "dtype"): self.dtype, ("numpy", "ndarray"): _ndarray, ("_codecs", "encode"): _bytes,
               ("builtins", "bytes"): _bytes, ("__builtin__", "bytes"): _bytes}  # fmt: skip
        for core in ("numpy.core", "numpy._core"):
            own.update({(f"{core}.multiarray", "_reconstruct"): self.reconstruct, (f"{core}.multiarray", "scalar"):
                        self.scalar, (f"{core}.numeric", "_frombuffer"): self.frombuffer})  # fmt: skip
        if own.keys() & allowed.keys():
            raise TypeError(f"allowed names globals this module builds: {sorted(own.keys() & allowed.keys())}")
        self.layouts = {t: _layout(t) for t in allowed.values() if isinstance(t, type)}
        return {**allowed, **own}

    def load(self, data: bytes, table: Mapping[tuple[str, str], Any]) -> Any:
        """Runs the pickle, then swaps each stub in the result for its value. The swap (in C++) changes lists,
        dicts and the slots and __dict__ of instances of the allowed classes in place, rebuilds tuples, makes
        each object array of its objects swapped in turn, and refuses a stub without its state, an object
        array that contains itself and containers nested deeper than `max_depth`. A stub anywhere else (a dict
        key, a set, a tuple subclass, another object: numpy puts none there) stays, and its reference count
        refuses it. The swap holds every object it visits until it ends, so no id is reused meanwhile."""
        unpickler = _Unpickler(io.BytesIO(data), table)
        result = unpickler.load()
        del unpickler  # its memo holds every object
        result = _core.swap_stubs(result, _Stub, self.layouts, _SCALARS, UnsafePickleError, self.max_depth)
        for i in range(len(self.arrays)):  # (indices: a loop variable would be one more reference)
            self.arrays[i].release()
        for stubs in (self.stubs, self.arrays):  # a stub referenced beyond its list sits where no swap reaches
            for i in range(len(stubs)):
                if sys.getrefcount(stubs[i]) > 2:
                    raise UnsafePickleError("a numpy object is held where it cannot be swapped in (a recursive "
                                            "tuple, a dict key, a set, an opaque object)")  # fmt: skip
        return result

    def charge(self, nbytes: int) -> None:
        self.left -= nbytes
        if self.left < 0:
            raise UnsafePickleError(f"its numpy arrays would hold more than {self.limit} bytes")

    def count(self, shape: Any) -> int:
        """The elements of an array of `shape`, a tuple of at most _MAX_NDIM sizes in 0..limit."""
        if type(shape) is tuple and len(shape) <= _MAX_NDIM:
            count, limit = 1, self.limit
            for n in shape:  # (a loop: quicker than all() over a generator for a cache's 1-d shapes)
                if type(n) is not int or not 0 <= n <= limit:
                    break
                count *= n
            else:
                return count
        raise UnsafePickleError(f"numpy array shape {_show(shape)} is not a tuple of at most {_MAX_NDIM} sizes "
                                f"in 0..{self.limit}")  # fmt: skip

    def array(self, data: Any, dt: np.dtype, shape: Any, fortran: bool) -> np.ndarray:
        one = type(shape) is tuple and len(shape) == 1 and type(shape[0]) is int and 0 <= shape[0] <= self.limit
        count = shape[0] if one else self.count(shape)  # (a cache's arrays are 1-d)
        if type(data) not in (bytes, bytearray, memoryview) or len(data) != count * dt.itemsize:
            raise UnsafePickleError(f"numpy array data is {_show(data)}, not the {count * dt.itemsize} bytes of "
                                    f"shape {shape} and dtype {dt}")  # fmt: skip
        self.charge(len(data))
        flat = np.frombuffer(data, dt, count)
        return flat.copy() if one else flat.reshape(shape, order="F" if fortran else "C").copy(order="K")

    def stub(self, stub: _Stub) -> _Stub:
        self.stubs.append(stub)
        return stub

    def dtype(self, *args: Any) -> _Stub:
        if not (len(args) == 3 and type(args[0]) is str and type(args[1]) is bool and type(args[2]) is bool):
            raise UnsafePickleError(f"numpy.dtype arguments {_show(args)} are not (descr, align, copy)")
        return self.stub(_DTypeStub(args[0]))

    def reconstruct(self, cls: Any, *args: Any) -> _Stub:
        if cls is not _ndarray:
            raise UnsafePickleError(f"numpy _reconstruct of {_show(cls)}, not of numpy.ndarray")
        stub = _ArrayStub(self)
        self.arrays.append(stub)
        return stub

    def scalar(self, dtype: Any, data: Any = _ABSENT, *rest: Any) -> np.generic:  # (inlined: a cache has 1,000)
        """`scalar(dtype, bytes)`: the numpy scalar itself, no stub. A BUILD aimed at it reaches
        `numpy.generic.__setstate__`, which ignores its argument (a test holds numpy to that). An integer or
        float one is its type of the struct-unpacked value (a NaN, whose payload a conversion could change,
        goes through numpy)."""
        fast = dtype.fast if type(dtype) is _DTypeStub else None
        if fast is not None and not rest and type(data) is bytes:
            size, unpack, make = fast
            if len(data) == size:
                (x,) = unpack(data)
                if x == x:
                    self.left -= size
                    if self.left < 0:
                        self.charge(0)
                    return make(x)
        dt = dtype.value if type(dtype) is _DTypeStub else _built_dtype(dtype)
        if dt is None or dt.hasobject or rest or type(data) is not bytes or len(data) != dt.itemsize:
            dt = _built_dtype(dtype)
            given = () if data is _ABSENT else (data, *rest)
            raise UnsafePickleError(f"numpy scalar of dtype {dt} from {_show(given)}, not {dt.itemsize} bytes")
        self.left -= dt.itemsize
        if self.left < 0:
            self.charge(0)
        return np.ndarray((), dt, data)[()]

    def frombuffer(self, buf: Any, dtype: Any, shape: Any, order: Any) -> _Stub:
        """numpy's array under protocol 5: `_frombuffer(buffer, dtype, shape, order)`, the buffer in-band."""
        dt = dtype.value if type(dtype) is _DTypeStub else None
        if dt is None or dt.hasobject or order not in ("C", "F"):
            dt = _built_dtype(dtype)
            raise UnsafePickleError(f"numpy _frombuffer of dtype {dt} in order {_show(order)}")
        data = buf.raw() if isinstance(buf, pickle.PickleBuffer) else buf
        stub = _Stub(self.array(data, dt, shape, order == "F"))
        self.stubs.append(stub)
        return stub


@functools.cache
def _layout(t: type) -> tuple[tuple[str, ...], bool]:
    """The slots an allowed class really has (its member descriptors), and whether it has a __dict__."""
    slots = (n for c in t.__mro__ for n, d in vars(c).items() if type(d) is types.MemberDescriptorType)
    return tuple(slots), t.__dictoffset__ != 0


def _attributes(g: Any) -> tuple:
    """What a BUILD opcode aimed at an allowed class or function can change."""
    last = g.__bases__ if isinstance(g, type) else (g.__defaults__, g.__kwdefaults__)
    return dict(vars(g)), g.__name__, g.__qualname__, last


def _restore(g: Any, attributes: tuple) -> None:
    names, g.__name__, g.__qualname__, last = attributes
    for k in set(vars(g)) - set(names):
        delattr(g, k)
    for k, v in names.items():
        if vars(g).get(k, _ABSENT) is not v:
            setattr(g, k, v)
    if not isinstance(g, type):
        g.__defaults__, g.__kwdefaults__ = last
    elif g.__bases__ != last:
        g.__bases__ = last


def loads(data: bytes, *, allowed: Mapping[tuple[str, str], Any], what: str, max_bytes: int,
          max_depth: int = MAX_DEPTH) -> Any:  # fmt: skip
    """Unpickles `data` (protocol 2 to 5), constructing numpy arrays, scalars and dtypes (built here) and the
    globals in `allowed` only: (module, name) -> the class or callable to use for it, e.g. an inert stand-in.

    `max_bytes` bounds len(data) and the bytes of all the arrays built (an object element counts 8). Raises
    UnsafePickleError for what is refused, ValueError for any other failure; messages start with `what`."""
    loader = _Loader(max_bytes, max_depth)
    table = loader.table(allowed)
    # A pickle can BUILD a global it names, setting attributes of a caller's class (a stand-in's `value`, say)
    # for every later load in the process: what BUILD can change is compared after the load, and restored.
    guarded = {id(g): g for v in table.values() for g in (getattr(v, "__func__", v),)
               if isinstance(g, (type, types.FunctionType))}  # fmt: skip
    before = [(g, _attributes(g)) for g in guarded.values()]
    was_enabled = gc.isenabled()
    gc.disable()  # every object made survives: the collector's passes meanwhile would find nothing to free
    try:
        if len(data) > max_bytes:
            raise UnsafePickleError(f"{len(data)} bytes, more than the {max_bytes} allowed")
        data = data if type(data) is bytes else bytes(data)  # (one immutable buffer, scanned and then run)
        problem = _core.scan_pickle(data)
        if problem is not None:
            raise UnsafePickleError(problem)
        result = loader.load(data, table)
        changed = [g.__qualname__ for g, attributes in before if _attributes(g) != attributes]
        if changed:
            raise UnsafePickleError(f"the pickle sets attributes of {changed[0]} (restored)")
        return result
    except UnsafePickleError as err:
        raise UnsafePickleError(f"{what}: {err}") from None
    except Exception as err:  # whatever a malformed program makes the machine raise is the input's fault
        raise ValueError(f"{what}: malformed pickle ({type(err).__name__}: {err})") from err
    finally:
        loader.stubs.clear()
        loader.arrays.clear()
        for g, attributes in before:
            if _attributes(g) != attributes:
                _restore(g, attributes)
        if was_enabled:
            gc.enable()




def read_pickle_file(path: str | Path, *, allowed: Mapping[tuple[str, str], Any], what: str, max_bytes: int,
                     max_depth: int = MAX_DEPTH) -> Any:  # fmt: skip
    """`loads` of a pickle file, plain or xz / gzip / bz2 compressed (told by its magic bytes) and decompressed
    with its output capped: the file and its content are each refused past `max_bytes`. Messages start with
    "<path> (<what>)"; an OSError opening or reading the file passes through unchanged."""
    label = f"{path} ({what})"
    with open(path, "rb") as f:
        size = f.seek(0, io.SEEK_END)
        if size > max_bytes:
            raise UnsafePickleError(f"{label}: the file holds {size} bytes, more than the {max_bytes} allowed")
        f.seek(0)
        head = f.read(6)
        f.seek(0)
        reader = next((r for magic, r in _COMPRESSED.items() if head.startswith(magic)), None)
        try:
            data = f.read() if reader is None else reader(f, max_bytes)
        except UnsafePickleError as err:
            raise UnsafePickleError(f"{label}: {err}") from None
        except (EOFError, lzma.LZMAError, zlib.error, OSError) as err:
            if isinstance(err, OSError) and err.errno is not None:  # the file's, not the data's (as bz2's are)
                raise
            raise ValueError(f"{label}: not a readable compressed stream ({type(err).__name__}: {err})") from err
    return loads(data, allowed=allowed, what=label, max_bytes=max_bytes, max_depth=max_depth)


def _read_capped(stream: BinaryIO, max_bytes: int) -> bytes:
    out = bytearray()
    while chunk := stream.read(min(1 << 20, max_bytes + 1 - len(out))):
        out += chunk
        if len(out) > max_bytes:
            raise UnsafePickleError(f"decompresses to more than the {max_bytes} bytes allowed")
    return bytes(out)


def _read_xz(f: BinaryIO, max_bytes: int) -> bytes:
    """An xz file as `lzma.LZMAFile` reads it: one stream and nothing after it in one call (never more than
    max_bytes + 1 bytes out); any other file (streams one after another, truncated, damaged) by LZMAFile."""
    stream = lzma.LZMADecompressor()
    try:
        data = stream.decompress(f.read(), max_length=max_bytes + 1)
    except lzma.LZMAError:
        data = None
    if data is not None and len(data) > max_bytes:
        raise UnsafePickleError(f"decompresses to more than the {max_bytes} bytes allowed")
    if data is not None and stream.eof and not stream.unused_data:
        return data
    f.seek(0)
    return _read_capped(lzma.LZMAFile(f), max_bytes)


_COMPRESSED = {b"\xfd7zXZ\x00": _read_xz, b"\x1f\x8b": lambda f, n: _read_capped(gzip.GzipFile(fileobj=f), n),
               b"BZh": lambda f, n: _read_capped(bz2.BZ2File(f), n)}  # fmt: skip
