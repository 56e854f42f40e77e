#include "common/pickle_scan.hpp"

#include <array>
#include <cstdint>
#include <cstdio>
#include <cstring>

namespace mojito::pickle {

namespace {

/// How the scan steps over an opcode's argument (pickletools' table, protocols 0 to 5).
enum class Arg : std::uint8_t {
  invalid,      // no such opcode
  refused,      // PERSID, BINPERSID, EXT1/2/4, NEXT_BUFFER, READONLY_BUFFER
  fixed,        // `size` bytes, opcode included
  length1,      // a 1-byte length, then that many bytes
  length4,      // a 4-byte little-endian length, then data
  length8,      // an 8-byte little-endian length, then data
  line,         // up to and including a newline
  two_lines,    // GLOBAL and INST: module and name, each ending in a newline
  put,          // PUT: a decimal memo index and a newline
  long_binput,  // LONG_BINPUT: a 4-byte memo index
  stop,
};

struct Opcode {
  Arg arg = Arg::invalid;
  std::uint8_t size = 0;     // for Arg::fixed
  const char* name = "";     // for Arg::refused
};

using Table = std::array<Opcode, 256>;

constexpr Table make_table() {
  Table t{};
  auto fixed = [&t](char code, std::uint8_t argument_bytes) {
    t[static_cast<unsigned char>(code)] = {Arg::fixed, static_cast<std::uint8_t>(1 + argument_bytes), ""};
  };
  auto set = [&t](char code, Arg arg) { t[static_cast<unsigned char>(code)] = {arg, 0, ""}; };
  auto refuse = [&t](char code, const char* name) { t[static_cast<unsigned char>(code)] = {Arg::refused, 0, name}; };
  // no argument
  for (char c : {'N', '\x88', '\x89', ']', 'a', 'e', 'l', ')', 't', '\x85', '\x86', '\x87', '}', 'd', 's', 'u',
                 '\x8f', '\x90', '\x91', '0', '2', '(', '1', '\x94', '\x93', 'R', 'b', 'o', '\x81', '\x92'})
    fixed(c, 0);
  fixed('J', 4);     // BININT
  fixed('K', 1);     // BININT1
  fixed('M', 2);     // BININT2
  fixed('G', 8);     // BINFLOAT
  fixed('h', 1);     // BINGET
  fixed('j', 4);     // LONG_BINGET
  fixed('q', 1);     // BINPUT (at most 255)
  fixed('\x80', 1);  // PROTO
  fixed('\x95', 8);  // FRAME
  for (char c : {'\x8a', 'U', 'C', '\x8c'}) set(c, Arg::length1);  // LONG1, SHORT_BINSTRING/BYTES/UNICODE
  for (char c : {'\x8b', 'T', 'B', 'X'}) set(c, Arg::length4);     // LONG4, BINSTRING, BINBYTES, BINUNICODE
  for (char c : {'\x8e', '\x96', '\x8d'}) set(c, Arg::length8);    // BINBYTES8, BYTEARRAY8, BINUNICODE8
  for (char c : {'I', 'L', 'S', 'V', 'F', 'g'}) set(c, Arg::line);  // INT, LONG, STRING, UNICODE, FLOAT, GET
  set('c', Arg::two_lines);  // GLOBAL
  set('i', Arg::two_lines);  // INST
  set('p', Arg::put);
  set('r', Arg::long_binput);
  set('.', Arg::stop);
  refuse('P', "PERSID");
  refuse('Q', "BINPERSID");
  refuse('\x82', "EXT1");
  refuse('\x83', "EXT2");
  refuse('\x84', "EXT4");
  refuse('\x97', "NEXT_BUFFER");
  refuse('\x98', "READONLY_BUFFER");
  return t;
}

constexpr Table kOpcodes = make_table();

/// The little-endian number in the (up to) `width` bytes of `data` from `at`: fewer when the data ends
/// first, as a truncated stream has them.
std::uint64_t little_endian(std::string_view data, std::size_t at, std::size_t width) {
  std::uint64_t v = 0;
  const std::size_t end = at + width < data.size() ? at + width : data.size();
  for (std::size_t k = end; k > at; --k) v = (v << 8) | static_cast<unsigned char>(data[k - 1]);
  return v;
}

/// Whether `digits` is a non-empty run of ASCII digits whose value is at most `limit`.
bool decimal_at_most(std::string_view digits, std::uint64_t limit) {
  if (digits.empty()) return false;
  std::uint64_t v = 0;  // at most `limit`, a byte offset: v * 10 + 9 cannot overflow
  bool over = false;
  for (char c : digits) {
    if (c < '0' || c > '9') return false;
    if (!over) {
      v = v * 10 + static_cast<std::uint64_t>(c - '0');
      over = v > limit;
    }
  }
  return !over;
}

std::string at_byte(const char* what, std::size_t i) {
  return std::string(what) + " at byte " + std::to_string(i) + " names a memo index past its offset";
}

}  // namespace

std::optional<std::string> scan(std::string_view data) {
  const std::size_t n = data.size();
  const auto protocol = n < 3 ? 0 : static_cast<unsigned char>(data[1]);
  if (n < 3 || static_cast<unsigned char>(data[0]) != 0x80 || protocol < 2 || protocol > 5)
    return "not a pickle of protocol 2 to 5";
  std::size_t i = 2;
  while (i < n) {
    const auto code = static_cast<unsigned char>(data[i]);
    const Opcode& op = kOpcodes[code];
    switch (op.arg) {
      case Arg::fixed:
        i += op.size;
        break;
      case Arg::length1:
        if (i + 1 >= n) return "truncated (no STOP opcode)";
        i += 2 + static_cast<unsigned char>(data[i + 1]);
        break;
      case Arg::length4:
      case Arg::length8: {
        const std::size_t width = op.arg == Arg::length4 ? 4 : 8;
        const std::size_t start = i + 1 + width;  // the first byte of the data
        if (start > n || little_endian(data, i + 1, width) >= n - start) return "truncated (no STOP opcode)";
        i = start + little_endian(data, i + 1, width);
        break;
      }
      case Arg::long_binput:
        if (little_endian(data, i + 1, 4) > i) return at_byte("LONG_BINPUT", i);
        i += 5;
        break;
      case Arg::line:
      case Arg::two_lines:
      case Arg::put: {
        const char* first = i + 1 < n ? static_cast<const char*>(std::memchr(data.data() + i + 1, '\n', n - i - 1))
                                      : nullptr;
        const char* end = first;
        if (end != nullptr && op.arg == Arg::two_lines) {
          const std::size_t after = static_cast<std::size_t>(end - data.data()) + 1;
          end = after < n ? static_cast<const char*>(std::memchr(data.data() + after, '\n', n - after)) : nullptr;
        }
        if (end == nullptr) return "truncated (no STOP opcode)";
        const auto e = static_cast<std::size_t>(end - data.data());
        if (op.arg == Arg::put && !decimal_at_most(data.substr(i + 1, e - i - 1), i)) return at_byte("PUT", i);
        i = e + 1;
        break;
      }
      case Arg::stop:
        if (i + 1 != n) return std::to_string(n - i - 1) + " bytes after the STOP opcode";
        return std::nullopt;
      case Arg::refused:
        return std::string("opcode ") + op.name + " refused";
      case Arg::invalid: {
        char hex[8];
        std::snprintf(hex, sizeof hex, "0x%02x", code);
        return std::string("invalid opcode ") + hex + " at byte " + std::to_string(i);
      }
    }
  }
  return "truncated (no STOP opcode)";
}

}  // namespace mojito::pickle
