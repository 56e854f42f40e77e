"""Memory-safe restricted unpickling for every pickle mojito reads: NAVSIM metric caches, NAVSIM / OpenScene
logs, NAVSIM submissions.

A pickle is a program, and an allow-list of globals is not enough when an allowed class trusts its state:
numpy's `dtype.__setstate__`, `ndarray.__setstate__`, `scalar` and `_frombuffer` take flags, shapes and sizes
from the stream (an object dtype over 8 stream bytes makes numpy read a `PyObject*` from them). So the stream is
run by mojito's own pickle machine (`mojito._core.unpickle`, in C++ after the opcode scan `scan_pickle`), not
by CPython's unpickler. Its rules:

- Globals are the caller's table ((module, name) -> the class or callable to use, e.g. an inert stand-in) and
  numpy's pickle globals (numpy 1 `numpy.core.*` and numpy 2 `numpy._core.*` paths, `numpy.dtype`,
  `numpy.ndarray`), which the machine builds itself and never calls: a dtype from a closed set of descr
  strings, byte orders and sizes; an array from a checked shape, dtype and byte count (`_reconstruct` +
  BUILD, `_frombuffer`), or an object array of one object per element; a scalar of exactly its dtype's
  bytes (an integer or float one as its type of the decoded value, bit for bit; a NaN through numpy).
  `numpy.ndarray` is only ever `_reconstruct`'s argument. Protocol 2 spells bytes `_codecs.encode(text,
  'latin1')`: that too.
- A dtype or array of `_reconstruct` waits for its BUILD state in the one stack slot it was pushed to (and
  in memo slots, which its BUILD updates); used anywhere else before it (copied to the stack again, in a
  container, a call, the result) it is refused, so nothing ever holds a half-made one.
- BUILD is refused on a global (it would set attributes of a caller's class for every later load) and on
  numpy objects (their `__setstate__` trusts the state). SETITEM, APPEND and ADDITEMS change dicts, lists
  and sets only.
- Bounds, checked before what they guard is allocated: the input (and decompressed) size; the bytes of all
  arrays and scalars one load builds (an object element counts 8); the nesting of tuples (hashing a deeper
  one recurses in C without a bound) and of object arrays in one another (numpy frees them recursively);
  memo indices, which must be dense as every pickler writes them (CPython's unpickler, before gh-115952,
  zero-fills a memo table sized by the largest index: 7 bytes could ask for gigabytes). Lists, dicts and
  instances may nest deeply: nothing walks them recursively in C, and Python meets its recursion limit.

Every failure is a ValueError: `UnsafePickleError` for what these rules refuse, a chained ValueError for a
malformed stream.
"""

from __future__ import annotations

import bz2
import gc
import gzip
import io
import lzma
import pickle
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, BinaryIO

from mojito import _core

__all__ = ["MAX_DEPTH", "UnsafePickleError", "loads", "read_pickle_file"]

MAX_DEPTH = 100  # tuples within tuples (an official metric cache has none), object arrays within object arrays
# the globals the machine builds itself, which a caller's table may not name
_BUILT = frozenset([("numpy", "dtype"), ("numpy", "ndarray"), ("_codecs", "encode"), ("builtins", "bytes"),
                    ("__builtin__", "bytes")] + [(f"{core}.{module}", name) for core in ("numpy.core", "numpy._core")
                    for module, name in (("multiarray", "_reconstruct"), ("multiarray", "scalar"),
                                         ("numeric", "_frombuffer"))])  # fmt: skip


class UnsafePickleError(pickle.UnpicklingError, ValueError):
    """A pickle refused here: a global outside the allow-list, numpy state failing its checks, a malformed
    opcode stream, an input past a bound."""


def loads(data: bytes, *, allowed: Mapping[tuple[str, str], Any], what: str, max_bytes: int,
          max_depth: int = MAX_DEPTH) -> Any:  # fmt: skip
    """Unpickles `data` (protocol 2 to 5), constructing numpy arrays, scalars and dtypes (built by the machine)
    and the globals in `allowed` only: (module, name) -> the class or callable to use for it.

    `max_bytes` bounds len(data) and the bytes of all the arrays built. Raises UnsafePickleError for what is
    refused, ValueError for any other failure; messages start with `what`."""
    clash = _BUILT & allowed.keys()
    if clash:
        raise TypeError(f"allowed names globals this module builds: {sorted(clash)}")
    if len(data) > max_bytes:
        raise UnsafePickleError(f"{what}: {len(data)} bytes, more than the {max_bytes} allowed")
    data = data if type(data) is bytes else bytes(data)  # (one immutable buffer, scanned and then run)
    table = allowed if type(allowed) is dict else dict(allowed)
    was_enabled = gc.isenabled()
    gc.disable()  # every object made survives: the collector's passes meanwhile would find nothing to free
    try:
        return _core.unpickle(data, table, UnsafePickleError, max_bytes, max_depth)
    except UnsafePickleError as err:
        raise UnsafePickleError(f"{what}: {err}") from None
    except Exception as err:  # whatever a malformed program makes the machine raise is the input's fault
        raise ValueError(f"{what}: malformed pickle ({type(err).__name__}: {err})") from err
    finally:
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
