// Point-cloud files: PCD (every encoding and field type; read here, written through PCL), raw nuScenes /
// KITTI `.bin`.
//
// PCL stays inside pcd_io.cpp: this header uses only std types, so including it costs nothing.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "lidar/cloud.hpp"
#include "lidar/pcd_header.hpp"

namespace mojito::lidar {

/// A dense row-major (rows, cols) table of values with a name per column.
template <class T>
struct PointTable {
  std::vector<std::string> names;
  Index rows = 0, cols = 0;
  std::vector<T> values;  // rows * cols
};

/// Reads a PCD file (ascii, binary or binary_compressed; fields of any PCD type, converted to T).
/// A field with COUNT n > 1 becomes n columns named name_0 .. name_{n-1}; PCL's "_" padding fields are
/// skipped. Organised clouds keep every point (NaN rows included), rows = WIDTH * HEIGHT. Bytes after the
/// last point are ignored (NAVSIM pads its files with zeros).
/// The header is parsed strictly (parse_pcd_header) and every size it implies is checked against the
/// file's before anything is allocated; the body is decoded here (PCL's reader trusts the header, and
/// PCL 1.13 reads some damaged headers out of bounds), with PCL's bounded LZF decoder for
/// binary_compressed. Values equal PCL's reader's bit for bit on well-formed files; ascii values must be
/// numbers of their field's type (integers in range; "nan"/"inf" for floats). Throws
/// std::invalid_argument for a missing, corrupt or truncated file.
template <class T>
PointTable<T> read_pcd(const std::string& path);

/// Writes `values` (rows x cols, any strides) as an unorganised PCD (WIDTH rows, HEIGHT 1) through PCL's
/// writer, one field per column. Values are converted to each field's type (integers saturate, NaN -> 0).
void write_pcd(const std::string& path, const CloudView& values, const std::vector<std::string>& names,
               const std::vector<PcdType>& types, PcdEncoding encoding);

/// Reads a headerless little-endian float32 file of `cols` values per point (nuScenes .pcd.bin: 5,
/// KITTI velodyne .bin: 4). Throws std::invalid_argument if the size is not a whole number of points.
PointTable<float> read_bin(const std::string& path, int cols);

}  // namespace mojito::lidar
