// The header of a PCD file (PCL's Point Cloud Data format, v0.6 / v0.7), parsed strictly.
//
// The header is the only part of a PCD file that says how large everything else is, so it is checked
// here completely before anything is allocated: each key at most once, every value well-formed, every size
// bounded (kMaxPcdValues values per point, WIDTH x HEIGHT below 2^32). How many bytes the body must hold
// is then a function of the header alone (`body_bytes`), which the reader compares with the file's size.
// No PCL here: only std types, so this is testable on its own.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace mojito::lidar {

/// A PCD field type: 'F' (float, size 4 or 8), 'I' (signed) or 'U' (unsigned) integer of size 1, 2, 4 or 8.
struct PcdType {
  char kind = 'F';
  int size = 4;
};

enum class PcdEncoding { ascii, binary, binary_compressed };

/// "ascii", "binary" or "binary_compressed"; throws std::invalid_argument otherwise.
PcdEncoding parse_pcd_encoding(const std::string& name);

/// Values per point (the sum of every field's COUNT) a header may declare: far above any real descriptor
/// (FPFH 33, SHOT 352, ESF 640), and small enough that a file of a few bytes cannot ask for millions of
/// column names.
inline constexpr std::uint64_t kMaxPcdValues = 65536;
/// Bytes of header a reader reads before giving up on finding its DATA line.
inline constexpr std::size_t kMaxPcdHeaderBytes = std::size_t(1) << 20;

struct PcdField {
  std::string name;  // "_" marks PCL's padding: bytes (or ascii values) that are skipped
  PcdType type;
  std::uint32_t count = 1;  // values of this field per point
  bool padding() const { return name == "_"; }
  std::uint64_t bytes() const { return std::uint64_t(type.size) * count; }
};

struct PcdHeader {
  std::vector<PcdField> fields;
  std::uint32_t width = 0, height = 1;
  PcdEncoding encoding = PcdEncoding::ascii;
  std::size_t body_offset = 0;  // the first byte after the DATA line

  std::uint64_t points() const { return std::uint64_t(width) * height; }
  /// Bytes of one point in the binary layout (fields interleaved, padding included).
  std::uint64_t record_bytes() const;
  /// Bytes of one point without the padding fields: binary_compressed stores field by field without them.
  std::uint64_t packed_bytes() const;
  /// Values of one point, padding included: the tokens of an ascii line.
  std::uint64_t values_per_point() const;
  /// Output columns: one per value of every non-padding field.
  std::uint64_t columns() const;
};

/// Parses the header at the start of `text`, the file's first bytes (`whole_file`: all of them; otherwise
/// a last line without its newline may go on and is not read). Empty lines and '#' comments are skipped; a
/// line of only whitespace, an unknown or repeated key, a malformed value, FIELDS/SIZE/TYPE/COUNT of
/// different lengths, a missing FIELDS/SIZE/TYPE/WIDTH/DATA or POINTS != WIDTH x HEIGHT throw
/// std::invalid_argument saying what was wrong (without the file name; the reader adds it). DATA ends the
/// header.
PcdHeader parse_pcd_header(std::string_view text, bool whole_file = true);

}  // namespace mojito::lidar
