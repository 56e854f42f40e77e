"""What reading a damaged `.npz` can raise: numpy's reader lets through the zip module's, zlib's, and (for an
array header it cannot parse) the tokenizer's and the parser's own errors. Readers of our npz files catch these
and say which file is unreadable."""

from __future__ import annotations

import tokenize
import zipfile
import zlib

# a damaged zip directory can claim encryption (RuntimeError) or another codec (NotImplementedError)
NPZ_ERRORS: tuple[type[BaseException], ...] = (
    zipfile.BadZipFile, zlib.error, ValueError, EOFError, OSError, KeyError, RuntimeError, NotImplementedError,
    SyntaxError, tokenize.TokenError,
)
