"""The mutation engine: new inputs from a corpus by byte, number, line and splice mutations (blind, not
coverage-guided), deterministic for a seed so that any run can be repeated."""

from __future__ import annotations

import random
import re
import struct
from typing import Callable, Sequence

# Values that sit on the edges parsers get wrong: zero, one, sign bits, type limits, sizes near 2^k.
INTERESTING_INTS = (0, 1, 2, 3, 7, 8, 15, 16, 17, 31, 32, 63, 64, 127, 128, 255, 256, 999, 1000, 4095, 4096,
                    65535, 65536, 65537, 999999, 2**24, 2**31 - 1, 2**31, 2**32 - 1, 2**32, 2**63 - 1, 2**64 - 1)
INTERESTING_NUMBERS = (b"0", b"-0", b"1", b"-1", b"2", b"3", b"4", b"8", b"10", b"64", b"255", b"65536",
                       b"999999", b"2147483647", b"2147483648", b"4294967295", b"4294967296",
                       b"18446744073709551615", b"99999999999999999999", b"1e38", b"-3e38", b"1e39", b"1e308",
                       b"1e-45", b"nan", b"-inf", b"inf", b"0.5", b"1.5", b"+7", b"0x10", b"", b" ")
BLANKS = (b" ", b"\t", b"\r", b" \t", b"\x0b", b"\x0c")
_NUMBER = re.compile(rb"[-+]?[0-9]+(?:\.[0-9]*)?(?:[eE][-+]?[0-9]+)?")


class Mutator:
    """Mutates byte strings: `mutate(data, corpus)` applies a few random mutations (1 to 8, most often 1-2)."""

    def __init__(self, rng: random.Random, dictionary: Sequence[bytes] = (), max_size: int = 1 << 16):
        self.rng = rng
        self.dictionary = tuple(dictionary)
        self.max_size = max_size
        self._ops: list[Callable[[bytearray, Sequence[bytes]], None]] = [
            self._flip_bit, self._set_byte, self._insert_bytes, self._delete_range, self._duplicate_range,
            self._splice, self._insert_token, self._overwrite_int, self._replace_number, self._line_op,
            self._line_op, self._truncate]

    def mutate(self, data: bytes, corpus: Sequence[bytes] = ()) -> bytes:
        buf = bytearray(data)
        limit = max(self.max_size, len(data))
        for _ in range(min(8, 1 + int(self.rng.expovariate(1.2)))):
            self.rng.choice(self._ops)(buf, corpus)
            if len(buf) > limit:
                del buf[limit:]
        return bytes(buf)

    # ---- byte-level
    def _pos(self, buf: bytearray, end_ok: bool = False) -> int:
        """A position, biased to the first 512 bytes (where headers are)."""
        n = len(buf) + (1 if end_ok else 0)
        if n <= 0:
            return 0
        return self.rng.randrange(min(n, 512)) if self.rng.random() < 0.6 else self.rng.randrange(n)

    def _flip_bit(self, buf: bytearray, corpus: Sequence[bytes]) -> None:
        if buf:
            buf[self._pos(buf)] ^= 1 << self.rng.randrange(8)

    def _set_byte(self, buf: bytearray, corpus: Sequence[bytes]) -> None:
        if buf:
            buf[self._pos(buf)] = self.rng.choice((0, 0xFF, 0x7F, 0x80, 0x20, 0x0A, 0x0D, 0x09, 0x30, 0x39,
                                                   self.rng.randrange(256)))

    def _insert_bytes(self, buf: bytearray, corpus: Sequence[bytes]) -> None:
        at = self._pos(buf, end_ok=True)
        buf[at:at] = bytes(self.rng.randrange(256) for _ in range(self.rng.randint(1, 8)))

    def _delete_range(self, buf: bytearray, corpus: Sequence[bytes]) -> None:
        if buf:
            at = self._pos(buf)
            del buf[at:at + self.rng.randint(1, 64)]

    def _duplicate_range(self, buf: bytearray, corpus: Sequence[bytes]) -> None:
        if buf:
            a = self._pos(buf)
            chunk = bytes(buf[a:a + self.rng.randint(1, 256)])
            at = self._pos(buf, end_ok=True)
            buf[at:at] = chunk

    def _splice(self, buf: bytearray, corpus: Sequence[bytes]) -> None:
        other = self.rng.choice(corpus) if corpus else b""
        if other:
            a = self.rng.randrange(len(other))
            at = self._pos(buf, end_ok=True)
            buf[at:at + self.rng.randint(0, 64)] = other[a:a + self.rng.randint(1, 512)]

    def _insert_token(self, buf: bytearray, corpus: Sequence[bytes]) -> None:
        token = self.rng.choice(self.dictionary + BLANKS + (b"\n",))
        at = self._pos(buf, end_ok=True)
        buf[at:at] = token

    def _overwrite_int(self, buf: bytearray, corpus: Sequence[bytes]) -> None:
        width = self.rng.choice((1, 2, 4, 8))
        value = self.rng.choice(INTERESTING_INTS) ^ (self.rng.choice((0, -1)) & ((1 << 8 * width) - 1))
        raw = struct.pack("<Q", value & (2**64 - 1))[:width]
        at = self._pos(buf, end_ok=True)
        buf[at:at + width] = raw

    # ---- text-level: numbers and lines (header formats are text)
    def _replace_number(self, buf: bytearray, corpus: Sequence[bytes]) -> None:
        head = bytes(buf[:4096])
        numbers = list(_NUMBER.finditer(head))
        if numbers:
            m = self.rng.choice(numbers)
            buf[m.start():m.end()] = self.rng.choice(INTERESTING_NUMBERS)

    def _line_op(self, buf: bytearray, corpus: Sequence[bytes]) -> None:
        """Duplicate, delete, swap or move a line of the first 4 KB, or insert a blank or dictionary line."""
        head_end = min(len(buf), 4096)
        lines = bytes(buf[:head_end]).split(b"\n")
        if len(lines) < 2:
            return
        body_line = len(lines) - 1  # the last piece may run on past 4 KB: keep it in place
        i, j = self.rng.randrange(body_line), self.rng.randrange(body_line + 1)
        op = self.rng.randrange(6)
        if op == 0:
            lines.insert(j, lines[i])
        elif op == 1:
            del lines[i]
        elif op == 2 and j < body_line:
            lines[i], lines[j] = lines[j], lines[i]
        elif op == 3:
            lines.insert(j, lines.pop(i))
        elif op == 4:
            lines.insert(j, self.rng.choice(BLANKS + (b"",)))
        else:
            token = self.rng.choice(self.dictionary) if self.dictionary else b"#"
            lines.insert(j, token + b" " + self.rng.choice(INTERESTING_NUMBERS))
        buf[:head_end] = b"\n".join(lines)

    def _truncate(self, buf: bytearray, corpus: Sequence[bytes]) -> None:
        if buf:
            del buf[self.rng.randrange(len(buf) + 1):]
