// read_pcd: the body of a PCD file decoded from a strictly parsed header (pcd_header.hpp).
//
// Every size is bounded by the file before it is allocated: binary needs POINTS x record bytes after the
// header; binary_compressed a compressed size within the file, an uncompressed size of exactly POINTS x
// packed record and at most LZF's expansion of it; ascii at least two bytes per value. Only PCL's LZF
// decoder (bounded by both buffer lengths) is used from PCL.
#include <pcl/io/lzf.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string_view>

#include "lidar/pcd_io.hpp"

namespace mojito::lidar {

namespace {

// An uninitialised byte buffer (filled by a read straight away).
struct Bytes {
  std::unique_ptr<std::uint8_t[]> data;
  std::size_t size = 0;
  explicit Bytes(std::size_t n) : data(new std::uint8_t[std::max<std::size_t>(n, 1)]), size(n) {}
  std::string_view text() const { return {reinterpret_cast<const char*>(data.get()), size}; }
};

class PcdFile {
 public:
  explicit PcdFile(const std::string& path) : path_(path), f_(path, std::ios::binary | std::ios::ate) {
    const std::streamoff end = f_ ? std::streamoff(f_.tellg()) : -1;
    if (end < 0) throw std::invalid_argument("cannot open '" + path + "': no such file or not readable");
    size_ = std::uint64_t(end);
  }
  std::uint64_t size() const { return size_; }
  Bytes read(std::uint64_t offset, std::uint64_t n) {
    Bytes b(static_cast<std::size_t>(n));
    f_.seekg(std::streamoff(offset));
    if (!f_.read(reinterpret_cast<char*>(b.data.get()), std::streamsize(n)))
      throw std::invalid_argument("failed to read " + std::to_string(n) + " bytes of '" + path_ + "'");
    return b;
  }
  std::invalid_argument corrupt(const std::string& why) const {
    return std::invalid_argument("corrupt PCD file '" + path_ + "': " + why);
  }

 private:
  std::string path_;
  std::ifstream f_;
  std::uint64_t size_ = 0;
};

// Calls fn(S{}) with S the C++ type of a (validated) PCD field type.
template <class Fn>
decltype(auto) with_type(PcdType t, Fn&& fn) {
  if (t.kind == 'F') return t.size == 4 ? fn(float{}) : fn(double{});
  if (t.kind == 'I') {
    if (t.size == 1) return fn(std::int8_t{});
    if (t.size == 2) return fn(std::int16_t{});
    if (t.size == 4) return fn(std::int32_t{});
    return fn(std::int64_t{});
  }
  if (t.size == 1) return fn(std::uint8_t{});
  if (t.size == 2) return fn(std::uint16_t{});
  if (t.size == 4) return fn(std::uint32_t{});
  return fn(std::uint64_t{});
}

// One output column: where its value of row 0 is in the decoded body, and the bytes between rows.
struct Column {
  PcdType type;
  std::size_t offset, stride;
};

// Binary: records of all fields interleaved, padding included. binary_compressed: each non-padding field's
// values of all points in turn (PCL's writer), so a column's stride is its field's size x count.
std::vector<Column> columns(const PcdHeader& h) {
  std::vector<Column> cols;
  const std::size_t record = h.record_bytes(), n = h.points();
  std::size_t offset = 0;
  for (const PcdField& f : h.fields) {
    if (!f.padding())
      for (std::uint32_t k = 0; k < f.count; ++k) {
        const std::size_t at = std::size_t(k) * std::size_t(f.type.size);
        if (h.encoding == PcdEncoding::binary_compressed) cols.push_back({f.type, offset * n + at, f.bytes()});
        else cols.push_back({f.type, offset + at, record});
      }
    if (h.encoding != PcdEncoding::binary_compressed || !f.padding()) offset += f.bytes();
  }
  return cols;
}

template <class T>
PointTable<T> empty_table(const PcdHeader& h) {
  PointTable<T> t;
  for (const PcdField& f : h.fields)
    if (!f.padding())
      for (std::uint32_t k = 0; k < f.count; ++k)
        t.names.push_back(f.count == 1 ? f.name : f.name + "_" + std::to_string(k));
  t.rows = Index(h.points());
  t.cols = Index(t.names.size());
  t.values.resize(std::size_t(t.rows) * std::size_t(t.cols));
  return t;
}

template <class T>
void copy_columns(const std::uint8_t* body, const std::vector<Column>& cols, PointTable<T>& t) {
  for (std::size_t c = 0; c < cols.size(); ++c)
    with_type(cols[c].type, [&](auto tag) {
      using S = decltype(tag);
      const std::uint8_t* p = body + cols[c].offset;
      T* dst = t.values.data() + c;
      for (Index r = 0; r < t.rows; ++r, p += cols[c].stride, dst += t.cols) {
        S s;
        std::memcpy(&s, p, sizeof(S));
        *dst = static_cast<T>(s);
      }
    });
}

// One ascii value of type S: the whole token must be a number of that type (an integer field takes an
// integral value in range, "3" or "3.0"; a float field also "nan", "inf"). Returns false otherwise.
template <class S>
bool parse_value(std::string_view tok, S& out) {
  const char* b = tok.data();
  const char* const e = b + tok.size();
  if (e - b > 1 && *b == '+' && b[1] != '-') ++b;  // strtod takes a '+', from_chars does not
  if constexpr (std::is_floating_point_v<S>) {
    const auto [p, ec] = std::from_chars(b, e, out);
    return ec == std::errc() && p == e;
  } else {
    using Wide = std::conditional_t<std::is_signed_v<S>, std::int64_t, std::uint64_t>;
    Wide w = 0;
    const auto [p, ec] = std::from_chars(b, e, w);
    if (ec == std::errc() && p == e) {
      if (w < Wide(std::numeric_limits<S>::lowest()) || w > Wide(std::numeric_limits<S>::max())) return false;
      out = static_cast<S>(w);
      return true;
    }
    double d = 0;
    const auto [q, ec2] = std::from_chars(b, e, d);
    // bounds as doubles: lowest() is 0 or -2^(bits-1) (exact), max() + 1 = 2^bits (exact, an open bound)
    const double lo = double(std::numeric_limits<S>::lowest());
    const double hi = 2.0 * (double(std::numeric_limits<S>::max() / 2) + 1);
    if (ec2 != std::errc() || q != e || !(d >= lo && d < hi) || d != std::trunc(d)) return false;
    out = static_cast<S>(d);
    return true;
  }
}

template <class T>
void read_ascii(std::string_view body, const PcdHeader& h, PointTable<T>& t, const PcdFile& file) {
  struct Slot {
    PcdType type;
    Index column;  // -1: padding, not parsed
    const PcdField* field;
  };
  std::vector<Slot> slots;
  Index column = 0;
  for (const PcdField& f : h.fields)
    for (std::uint32_t k = 0; k < f.count; ++k) slots.push_back({f.type, f.padding() ? -1 : column++, &f});
  const std::size_t per_point = slots.size();
  auto is_sep = [](char c) { return c == ' ' || c == '\t' || c == '\r'; };
  std::size_t pos = 0;
  Index r = 0;
  while (r < t.rows && pos < body.size()) {
    std::size_t nl = body.find('\n', pos);
    if (nl == std::string_view::npos) nl = body.size();
    const std::string_view line = body.substr(pos, nl - pos);
    pos = nl + 1;
    std::size_t k = 0, i = 0;
    T* row = t.values.data() + std::size_t(r) * std::size_t(t.cols);
    while (true) {
      while (i < line.size() && is_sep(line[i])) ++i;
      if (i == line.size()) break;
      const std::size_t j = i;
      while (i < line.size() && !is_sep(line[i])) ++i;
      if (k < per_point && slots[k].column >= 0) {
        const Slot& s = slots[k];
        const std::string_view tok = line.substr(j, i - j);
        with_type(s.type, [&](auto tag) {
          decltype(tag) v;
          if (!parse_value(tok, v))
            throw file.corrupt("point " + std::to_string(r) + ", field '" + s.field->name + "': '" +
                               std::string(tok.substr(0, 40)) + "' is not a " + s.type.kind +
                               std::to_string(s.type.size) + " value");
          row[s.column] = static_cast<T>(v);
        });
      }
      ++k;
    }
    if (k == 0) continue;  // a blank line
    if (k != per_point)
      throw file.corrupt("point " + std::to_string(r) + " has " + std::to_string(k) + " values, expected " +
                         std::to_string(per_point));
    ++r;
  }
  if (r < t.rows)
    throw file.corrupt("truncated: " + std::to_string(r) + " of " + std::to_string(t.rows) + " points present");
}

PcdHeader read_header(PcdFile& file) {
  // A first small read holds almost every header; only a failure there reads up to kMaxPcdHeaderBytes.
  const std::uint64_t small = std::min<std::uint64_t>(file.size(), 65536);
  const std::uint64_t large = std::min<std::uint64_t>(file.size(), kMaxPcdHeaderBytes);
  try {
    try {
      return parse_pcd_header(file.read(0, small).text(), small == file.size());
    } catch (const std::invalid_argument&) {
      if (small == large) throw;
    }
    return parse_pcd_header(file.read(0, large).text(), large == file.size());
  } catch (const std::invalid_argument& e) {
    throw file.corrupt(e.what());
  }
}

}  // namespace

template <class T>
PointTable<T> read_pcd(const std::string& path) {
  PcdFile file(path);
  const PcdHeader h = read_header(file);
  const std::uint64_t n = h.points(), avail = file.size() - h.body_offset;
  if (h.encoding == PcdEncoding::ascii) {
    // each value takes at least one character and one separator: bound the table by the body
    if (n * h.values_per_point() * 2 > avail + 1)
      throw file.corrupt("truncated: " + std::to_string(n) + " points of " + std::to_string(h.values_per_point()) +
                         " values cannot fit in the " + std::to_string(avail) + " bytes after the header");
    PointTable<T> t = empty_table<T>(h);
    if (n > 0) read_ascii(file.read(h.body_offset, avail).text(), h, t, file);
    return t;
  }
  if (h.encoding == PcdEncoding::binary) {
    const std::uint64_t need = n * h.record_bytes();
    if (need > avail)
      throw file.corrupt("truncated: " + std::to_string(n) + " points of " + std::to_string(h.record_bytes()) +
                         " bytes need " + std::to_string(need) + " bytes, the file has " + std::to_string(avail));
    PointTable<T> t = empty_table<T>(h);
    if (n > 0) copy_columns(file.read(h.body_offset, need).data.get(), columns(h), t);
    return t;
  }
  const std::uint64_t packed = n * h.packed_bytes();
  if (avail < 8) {  // PCL writes the two sizes (zeros) even for an empty cloud, but older files may not
    if (packed == 0) return empty_table<T>(h);
    throw file.corrupt("truncated: no compressed sizes after the header");
  }
  std::uint32_t sizes[2];  // compressed, uncompressed (little-endian, as every machine we build for)
  std::memcpy(sizes, file.read(h.body_offset, 8).data.get(), 8);
  if (sizes[1] != packed)
    throw file.corrupt("the uncompressed size " + std::to_string(sizes[1]) + " is not POINTS x " +
                       std::to_string(h.packed_bytes()) + " bytes = " + std::to_string(packed));
  if (sizes[0] > avail - 8 || (packed > 0 && sizes[0] == 0))  // LZF reads a first byte whatever the length
    throw file.corrupt("the compressed size " + std::to_string(sizes[0]) + " does not fit the " +
                       std::to_string(avail - 8) + " bytes after the header");
  if (packed == 0) return empty_table<T>(h);  // no point, or only padding: nothing to decompress
  // LZF expands at most ~88x (a 3-byte back-reference copies up to 264 bytes): refuse to allocate more.
  if (packed > 100 * std::uint64_t(sizes[0]) + 1024) throw file.corrupt("impossible compression ratio");
  const Bytes compressed = file.read(h.body_offset + 8, sizes[0]);
  Bytes raw(static_cast<std::size_t>(packed));
  const unsigned got = pcl::lzfDecompress(compressed.data.get(), sizes[0], raw.data.get(), sizes[1]);
  if (got != sizes[1])
    throw file.corrupt("the compressed data is damaged (LZF decoded " + std::to_string(got) + " of " +
                       std::to_string(sizes[1]) + " bytes)");
  PointTable<T> t = empty_table<T>(h);
  copy_columns(raw.data.get(), columns(h), t);
  return t;
}

template PointTable<float> read_pcd<float>(const std::string&);
template PointTable<double> read_pcd<double>(const std::string&);

}  // namespace mojito::lidar
