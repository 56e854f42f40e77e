// The opcode scan that mojito.safe_pickle runs over a pickle before CPython's unpickler executes it.
//
// A pickle is a program for a stack machine; this walks its opcodes once, without executing them, and
// refuses what the restricted unpickler must never see: a protocol outside 2..5, an opcode CPython does
// not define, a persistent id, an extension code or an out-of-band buffer, bytes after STOP, a stream that
// ends before its STOP, and a PUT / LONG_BINPUT whose memo index exceeds its own byte offset (CPython's C
// unpickler, before gh-115952, zero-fills a memo table as large as the largest index: 7 bytes could ask
// for gigabytes; an honest pickler's indices count the objects before them, so stay below the offset).
// Pure C++ over a byte span: no Python here, testable on its own.
#pragma once

#include <optional>
#include <string>
#include <string_view>

namespace mojito::pickle {

/// Scans the opcodes of `data`, a whole pickle. Returns what is wrong with it, or nothing when it may be
/// run: "not a pickle of protocol 2 to 5", "opcode EXT1 refused", "invalid opcode 0xff at byte 2",
/// "PUT at byte 5 names a memo index past its offset", "3 bytes after the STOP opcode",
/// "truncated (no STOP opcode)".
std::optional<std::string> scan(std::string_view data);

}  // namespace mojito::pickle
