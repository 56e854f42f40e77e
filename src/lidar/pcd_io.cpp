// write_pcd through PCL's writer, and read_bin. The only translation unit that includes PCL's PCD headers
// (slow to compile); read_pcd is in pcd_read.cpp.
#include "lidar/pcd_io.hpp"

#include <pcl/PCLPointCloud2.h>
#include <pcl/io/pcd_io.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <stdexcept>
#include <type_traits>

namespace mojito::lidar {

namespace {

std::uint8_t pcl_datatype(const PcdType& t) {
  using F = pcl::PCLPointField;
  if (t.kind == 'F' && t.size == 4) return F::FLOAT32;
  if (t.kind == 'F' && t.size == 8) return F::FLOAT64;
  if (t.kind == 'I' && t.size == 1) return F::INT8;
  if (t.kind == 'I' && t.size == 2) return F::INT16;
  if (t.kind == 'I' && t.size == 4) return F::INT32;
  if (t.kind == 'I' && t.size == 8) return F::INT64;
  if (t.kind == 'U' && t.size == 1) return F::UINT8;
  if (t.kind == 'U' && t.size == 2) return F::UINT16;
  if (t.kind == 'U' && t.size == 4) return F::UINT32;
  if (t.kind == 'U' && t.size == 8) return F::UINT64;
  throw std::invalid_argument(std::string("unsupported PCD field type ") + t.kind + std::to_string(t.size));
}

// Saturating conversion (NaN -> 0) so that no out-of-range float reaches an integer cast.
template <class S>
void store(double v, std::uint8_t* p) {
  S s;
  if constexpr (std::is_floating_point_v<S>) {
    s = static_cast<S>(v);
  } else {
    constexpr double lo = double(std::numeric_limits<S>::lowest()), hi = double(std::numeric_limits<S>::max());
    if (std::isnan(v)) s = 0;
    else if (v <= lo) s = std::numeric_limits<S>::lowest();
    else if (v >= hi) s = std::numeric_limits<S>::max();
    else s = static_cast<S>(v);
  }
  std::memcpy(p, &s, sizeof(S));
}

void store_value(std::uint8_t datatype, double v, std::uint8_t* p) {
  using F = pcl::PCLPointField;
  switch (datatype) {
    case F::INT8: return store<std::int8_t>(v, p);
    case F::UINT8: return store<std::uint8_t>(v, p);
    case F::INT16: return store<std::int16_t>(v, p);
    case F::UINT16: return store<std::uint16_t>(v, p);
    case F::INT32: return store<std::int32_t>(v, p);
    case F::UINT32: return store<std::uint32_t>(v, p);
    case F::INT64: return store<std::int64_t>(v, p);
    case F::UINT64: return store<std::uint64_t>(v, p);
    case F::FLOAT32: return store<float>(v, p);
    default: return store<double>(v, p);
  }
}

}  // namespace

void write_pcd(const std::string& path, const CloudView& values, const std::vector<std::string>& names,
               const std::vector<PcdType>& types, PcdEncoding encoding) {
  if (values.cols < 1) throw std::invalid_argument("write_pcd needs at least one column");
  if (Index(names.size()) != values.cols || Index(types.size()) != values.cols)
    throw std::invalid_argument("write_pcd needs one name and one type per column (" + std::to_string(values.cols) +
                                " columns, " + std::to_string(names.size()) + " names, " +
                                std::to_string(types.size()) + " types)");
  if (values.rows > Index(std::numeric_limits<std::uint32_t>::max()))
    throw std::invalid_argument("write_pcd: too many points for the PCD format");
  for (const std::string& n : names)
    if (n.empty() || n.find_first_of(" \t\r\n") != std::string::npos)
      throw std::invalid_argument("PCD field names must be non-empty without whitespace, got '" + n + "'");

  pcl::PCLPointCloud2 cloud;
  cloud.width = static_cast<pcl::uindex_t>(values.rows);
  cloud.height = 1;
  cloud.is_dense = false;
  std::size_t offset = 0;
  for (std::size_t c = 0; c < names.size(); ++c) {
    pcl::PCLPointField f;
    f.name = names[c];
    f.datatype = pcl_datatype(types[c]);
    f.offset = static_cast<pcl::uindex_t>(offset);
    f.count = 1;
    offset += std::size_t(types[c].size);
    cloud.fields.push_back(f);
  }
  cloud.point_step = static_cast<pcl::uindex_t>(offset);
  cloud.row_step = static_cast<pcl::uindex_t>(offset * std::size_t(values.rows));
  cloud.data.resize(offset * std::size_t(values.rows));
  visit(values, [&](const auto& map) {
    for (Index r = 0; r < values.rows; ++r)
      for (Index c = 0; c < values.cols; ++c)
        store_value(cloud.fields[std::size_t(c)].datatype, double(map(r, c)),
                    cloud.data.data() + std::size_t(r) * offset + cloud.fields[std::size_t(c)].offset);
  });
  pcl::PCDWriter writer;
  int rc = -1;
  try {
    switch (encoding) {
      case PcdEncoding::ascii:  // 17 significant digits: exact for float64, and so for every float32
        rc = writer.writeASCII(path, cloud, Eigen::Vector4f::Zero(), Eigen::Quaternionf::Identity(), 17);
        break;
      case PcdEncoding::binary: rc = writer.writeBinary(path, cloud); break;
      case PcdEncoding::binary_compressed: rc = writer.writeBinaryCompressed(path, cloud); break;
    }
  } catch (const std::exception& e) {
    throw std::invalid_argument("cannot write PCD file '" + path + "': " + e.what());
  }
  if (rc < 0)
    throw std::invalid_argument("cannot write PCD file '" + path + "' (PCL error " + std::to_string(rc) + ")");
}

PointTable<float> read_bin(const std::string& path, int cols) {
  if (cols < 1) throw std::invalid_argument("read_bin needs cols >= 1");
  std::ifstream f(path, std::ios::binary | std::ios::ate);
  if (!f) throw std::invalid_argument("cannot open '" + path + "': no such file or not readable");
  const std::streamoff bytes = f.tellg();
  const std::streamoff record = std::streamoff(cols) * 4;
  if (bytes < 0 || bytes % record != 0)
    throw std::invalid_argument("'" + path + "' has " + std::to_string(bytes) + " bytes, not a whole number of " +
                                std::to_string(cols) + "-float32 points (" + std::to_string(record) + " bytes each)");
  PointTable<float> t;
  t.rows = Index(bytes / record);
  t.cols = cols;
  t.values.resize(std::size_t(t.rows) * std::size_t(cols));
  f.seekg(0);
  if (!f.read(reinterpret_cast<char*>(t.values.data()), bytes))
    throw std::invalid_argument("failed to read '" + path + "'");
  static_assert(std::numeric_limits<float>::is_iec559, "IEEE float32 expected");
  // The files are little-endian; so is every machine we build for (x86-64, aarch64).
  return t;
}

}  // namespace mojito::lidar
