#include "lidar/pcd_header.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <limits>
#include <map>
#include <stdexcept>

namespace mojito::lidar {

PcdEncoding parse_pcd_encoding(const std::string& name) {
  if (name == "ascii") return PcdEncoding::ascii;
  if (name == "binary") return PcdEncoding::binary;
  if (name == "binary_compressed") return PcdEncoding::binary_compressed;
  throw std::invalid_argument("unknown PCD encoding '" + name + "': expected ascii, binary or binary_compressed");
}

std::uint64_t PcdHeader::record_bytes() const {
  std::uint64_t n = 0;
  for (const PcdField& f : fields) n += f.bytes();
  return n;
}

std::uint64_t PcdHeader::packed_bytes() const {
  std::uint64_t n = 0;
  for (const PcdField& f : fields) n += f.padding() ? 0 : f.bytes();
  return n;
}

std::uint64_t PcdHeader::values_per_point() const {
  std::uint64_t n = 0;
  for (const PcdField& f : fields) n += f.count;
  return n;
}

std::uint64_t PcdHeader::columns() const {
  std::uint64_t n = 0;
  for (const PcdField& f : fields) n += f.padding() ? 0 : f.count;
  return n;
}

namespace {

// PCL splits header lines on these (boost::is_any_of("\t\r ")).
bool is_separator(char c) { return c == ' ' || c == '\t' || c == '\r'; }
bool is_blank(char c) { return is_separator(c) || c == '\v' || c == '\f'; }

std::vector<std::string_view> split(std::string_view line) {
  std::vector<std::string_view> tokens;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && is_separator(line[i])) ++i;
    const std::size_t j = i;
    while (i < line.size() && !is_separator(line[i])) ++i;
    if (i > j) tokens.push_back(line.substr(j, i - j));
  }
  return tokens;
}

std::string quoted(std::string_view s) {
  std::string q = "'";
  for (char c : s.substr(0, 40))  // control bytes shown as '?': the message stays one printable line
    q += (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7f) ? '?' : c;
  return q + (s.size() > 40 ? "...'" : "'");
}

// A decimal integer in [lo, hi]: digits only (no sign, no spaces), as PCL's writer prints them.
std::uint64_t parse_unsigned(std::string_view key, std::string_view v, std::uint64_t lo, std::uint64_t hi) {
  std::uint64_t x = 0;
  const auto [end, ec] = std::from_chars(v.data(), v.data() + v.size(), x);
  const bool digits = std::all_of(v.begin(), v.end(), [](char c) { return c >= '0' && c <= '9'; });
  if (!digits || ec != std::errc() || end != v.data() + v.size() || x < lo || x > hi)
    throw std::invalid_argument(std::string(key) + " value " + quoted(v) + " is not an integer in [" +
                                std::to_string(lo) + ", " + std::to_string(hi) + "]");
  return x;
}

double parse_real(std::string_view key, std::string_view v) {
  double x = 0;
  const char* b = v.data() + (!v.empty() && v[0] == '+' ? 1 : 0);
  const auto [end, ec] = std::from_chars(b, v.data() + v.size(), x);
  if (ec != std::errc() || end != v.data() + v.size() || !std::isfinite(x))
    throw std::invalid_argument(std::string(key) + " value " + quoted(v) + " is not a finite number");
  return x;
}

// The header's lines as (line number, tokens), up to and including DATA; sets `body_offset`.
struct Lines {
  std::vector<std::pair<int, std::vector<std::string_view>>> lines;
  std::size_t body_offset = 0;
  bool found_data = false;
};

Lines header_lines(std::string_view text, bool whole_file) {
  Lines out;
  std::size_t pos = 0;
  for (int number = 1; pos < text.size() && !out.found_data; ++number) {
    std::size_t nl = text.find('\n', pos);
    const bool last = nl == std::string_view::npos;
    if (last) nl = text.size();
    std::string_view line = text.substr(pos, nl - pos);
    if (last && !whole_file)  // the line may go on past `text`
      throw std::invalid_argument("no DATA line in the first " + std::to_string(text.size()) +
                                  " bytes (not a PCD file, or a header that is far too long)");
    pos = last ? nl : nl + 1;
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    if (line.empty()) continue;  // PCL skips empty lines too
    if (std::all_of(line.begin(), line.end(), is_blank))
      throw std::invalid_argument("header line " + std::to_string(number) +
                                  " holds only whitespace (PCL would end the header there)");
    std::vector<std::string_view> tokens = split(line);
    if (tokens.empty() || tokens[0][0] == '#') continue;  // a comment
    out.found_data = tokens[0] == "DATA";
    out.lines.emplace_back(number, std::move(tokens));
  }
  if (!out.found_data) throw std::invalid_argument("no DATA line in the header (not a PCD file, or truncated)");
  out.body_offset = pos;
  return out;
}

PcdType parse_type(std::string_view field, std::string_view type, std::string_view size) {
  const bool ok = (type == "F" && (size == "4" || size == "8")) ||
                  ((type == "I" || type == "U") && (size == "1" || size == "2" || size == "4" || size == "8"));
  if (!ok)
    throw std::invalid_argument("field " + quoted(field) + " has an invalid TYPE/SIZE " + quoted(type) + "/" +
                                quoted(size) + " (F: 4 or 8 bytes; I, U: 1, 2, 4 or 8)");
  return {type[0], size[0] - '0'};
}

}  // namespace

PcdHeader parse_pcd_header(std::string_view text, bool whole_file) {
  const Lines lines = header_lines(text, whole_file);
  // key -> (line number, values); FIELDS and its old name COLUMNS are one key
  std::map<std::string, std::pair<int, std::vector<std::string_view>>> seen;
  for (const auto& [number, tokens] : lines.lines) {
    std::string key(tokens[0]);
    static const char* const known[] = {"VERSION", "FIELDS", "COLUMNS", "SIZE", "TYPE", "COUNT",
                                        "WIDTH",   "HEIGHT", "VIEWPOINT", "POINTS", "DATA"};
    if (std::find(std::begin(known), std::end(known), key) == std::end(known))
      throw std::invalid_argument("unknown header line " + quoted(key) + " (line " + std::to_string(number) + ")");
    if (key == "COLUMNS") key = "FIELDS";
    const std::vector<std::string_view> values(tokens.begin() + 1, tokens.end());
    const auto [it, fresh] = seen.emplace(key, std::make_pair(number, values));
    if (!fresh)  // PCL would apply both lines in turn, each against a different state
      throw std::invalid_argument("duplicate header line " + key + " (lines " + std::to_string(it->second.first) +
                                  " and " + std::to_string(number) + ")");
  }
  auto values = [&](const char* key, bool required) -> const std::vector<std::string_view>* {
    const auto it = seen.find(key);
    if (it == seen.end()) {
      if (required) throw std::invalid_argument(std::string("no ") + key + " line in the header");
      return nullptr;
    }
    return &it->second.second;
  };
  auto single = [&](const char* key, const std::vector<std::string_view>& v) {
    if (v.size() != 1)
      throw std::invalid_argument(std::string(key) + " needs one value, got " + std::to_string(v.size()));
    return v[0];
  };

  PcdHeader h;
  h.body_offset = lines.body_offset;
  h.encoding = [&] {
    const std::string_view data = single("DATA", *values("DATA", true));
    if (data == "ascii") return PcdEncoding::ascii;
    if (data == "binary") return PcdEncoding::binary;
    if (data == "binary_compressed") return PcdEncoding::binary_compressed;
    throw std::invalid_argument("unknown DATA " + quoted(data) + ": expected ascii, binary or binary_compressed");
  }();
  if (const auto* v = values("VERSION", false)) single("VERSION", *v);
  if (const auto* v = values("VIEWPOINT", false)) {
    if (v->size() != 7) throw std::invalid_argument("VIEWPOINT needs 7 values (tx ty tz qw qx qy qz)");
    for (std::string_view x : *v) parse_real("VIEWPOINT", x);
  }

  const auto& names = *values("FIELDS", true);
  const auto& sizes = *values("SIZE", true);
  const auto& types = *values("TYPE", true);
  const auto* counts = values("COUNT", false);
  if (names.empty()) throw std::invalid_argument("FIELDS names no field");
  if (names.size() > kMaxPcdValues)
    throw std::invalid_argument("FIELDS names " + std::to_string(names.size()) + " fields, more than " +
                                std::to_string(kMaxPcdValues));
  if (sizes.size() != names.size() || types.size() != names.size() || (counts && counts->size() != names.size()))
    throw std::invalid_argument("FIELDS, SIZE, TYPE and COUNT have different lengths (" +
                                std::to_string(names.size()) + ", " + std::to_string(sizes.size()) + ", " +
                                std::to_string(types.size()) + ", " +
                                (counts ? std::to_string(counts->size()) : std::string("none")) + ")");
  std::uint64_t total = 0;
  for (std::size_t i = 0; i < names.size(); ++i) {
    PcdField f;
    f.name = std::string(names[i]);
    for (char c : f.name)
      if (static_cast<unsigned char>(c) < 0x21 || static_cast<unsigned char>(c) > 0x7e)
        throw std::invalid_argument("field name " + quoted(f.name) + " has a byte that is not printable ASCII");
    f.type = parse_type(names[i], types[i], sizes[i]);
    if (counts) f.count = std::uint32_t(parse_unsigned("COUNT", (*counts)[i], 1, kMaxPcdValues));
    total += f.count;
    if (total > kMaxPcdValues)
      throw std::invalid_argument("the fields hold more than " + std::to_string(kMaxPcdValues) +
                                  " values per point (COUNT)");
    h.fields.push_back(std::move(f));
  }

  constexpr std::uint64_t u32 = std::numeric_limits<std::uint32_t>::max();
  h.width = std::uint32_t(parse_unsigned("WIDTH", single("WIDTH", *values("WIDTH", true)), 0, u32));
  if (const auto* v = values("HEIGHT", false))
    h.height = std::uint32_t(parse_unsigned("HEIGHT", single("HEIGHT", *v), 1, u32));
  if (h.points() > u32)
    throw std::invalid_argument("WIDTH x HEIGHT = " + std::to_string(h.points()) + " points, more than 2^32 - 1");
  if (const auto* v = values("POINTS", false)) {
    const std::uint64_t points = parse_unsigned("POINTS", single("POINTS", *v), 0, u32);
    if (points != h.points())
      throw std::invalid_argument("POINTS " + std::to_string(points) + " is not WIDTH x HEIGHT = " +
                                  std::to_string(h.points()));
  }
  return h;
}

}  // namespace mojito::lidar
