// Bindings of the LiDAR front end (src/lidar): argument checks, numpy views, GIL release. No algorithms.
#include <pybind11/numpy.h>
#include <pybind11/stl.h>

#include <memory>
#include <optional>
#include <string>
#include <tuple>
#include <vector>

#include "bindings.hpp"
#include "lidar/fps_knn.hpp"
#include "lidar/pcd_io.hpp"
#include "lidar/pillar_group.hpp"

namespace py = pybind11;
using namespace mojito::lidar;

namespace {

// A typed, strided view over a 2-D float32/float64 numpy array (no copy). The Python layer has already
// made the array native-endian and aligned; anything else is refused here.
CloudView cloud_view(const py::array& a, const char* what, bool need_xyz = true) {
  if (a.ndim() != 2)
    throw py::value_error(std::string(what) + " must be a 2-D (M, C) array, got " + std::to_string(a.ndim()) + "-D");
  CloudView v;
  if (a.dtype().equal(py::dtype::of<float>())) v.scalar = Scalar::f32;
  else if (a.dtype().equal(py::dtype::of<double>())) v.scalar = Scalar::f64;
  else throw py::type_error(std::string(what) + " must be float32 or float64, got " + std::string(py::str(a.dtype())));
  const auto item = a.itemsize();
  if (a.strides(0) % item != 0 || a.strides(1) % item != 0 || reinterpret_cast<std::uintptr_t>(a.data()) % item != 0)
    throw py::value_error(std::string(what) + " must be aligned (strides a multiple of the item size)");
  v.data = a.data();
  v.rows = a.shape(0);
  v.cols = a.shape(1);
  v.row_stride = a.strides(0) / item;
  v.col_stride = a.strides(1) / item;
  if (need_xyz) v.check();
  return v;
}

PillarOptions pillar_options(std::tuple<double, double> xr, std::tuple<double, double> yr,
                             std::tuple<double, double> zr, std::tuple<int, int> grid, int num_pillars,
                             int points_per_pillar, const std::vector<std::string>& features, const std::string& pad) {
  PillarOptions o;
  std::tie(o.x_lo, o.x_hi) = xr;
  std::tie(o.y_lo, o.y_hi) = yr;
  std::tie(o.z_lo, o.z_hi) = zr;
  std::tie(o.nx, o.ny) = grid;
  o.num_pillars = num_pillars;
  o.points_per_pillar = points_per_pillar;
  o.features.clear();
  for (const auto& f : features) o.features.push_back(Feature::parse(f));
  o.pad = parse_pad_mode(pad);
  return o;
}

// Freshly allocated token arrays with an optional leading batch dimension, and the view filling them.
struct TokenArrays {
  py::array_t<float> points, centers;
  py::array_t<std::int32_t> cells, counts;
  py::array_t<bool> mask;

  TokenArrays(std::optional<py::ssize_t> batch, py::ssize_t K, py::ssize_t N, py::ssize_t F) {
    auto shape = [&](std::vector<py::ssize_t> s) {
      if (batch) s.insert(s.begin(), *batch);
      return s;
    };
    points = py::array_t<float>(shape({K, N, F}));
    centers = py::array_t<float>(shape({K, 3}));
    cells = py::array_t<std::int32_t>(shape({K}));
    counts = py::array_t<std::int32_t>(shape({K}));
    mask = py::array_t<bool>(shape({K}));
  }
  TokensView view() {
    return {points.mutable_data(), centers.mutable_data(), cells.mutable_data(), counts.mutable_data(),
            mask.mutable_data()};
  }
  py::tuple as_tuple() const { return py::make_tuple(points, centers, cells, counts, mask); }
};

// A numpy array that owns a std::vector's buffer (no copy).
template <class T>
py::array_t<T> adopt(std::vector<T>&& values, std::vector<py::ssize_t> shape) {
  auto holder = std::make_unique<std::vector<T>>(std::move(values));
  T* data = holder->data();
  py::capsule owner(holder.get(), [](void* p) { delete static_cast<std::vector<T>*>(p); });
  holder.release();
  return py::array_t<T>(shape, data, owner);
}

template <class T>
py::tuple table_to_python(PointTable<T>&& t) {
  const auto rows = py::ssize_t(t.rows), cols = py::ssize_t(t.cols);
  py::list names;
  for (const auto& n : t.names) names.append(n);
  return py::make_tuple(adopt(std::move(t.values), {rows, cols}), names);
}

}  // namespace

namespace mojito::bind {

void lidar(py::module_& m) {
  m.def(
      "pillar_group",
      [](const py::array& points, std::tuple<double, double> xr, std::tuple<double, double> yr,
         std::tuple<double, double> zr, std::tuple<int, int> grid, int K, int N, const std::vector<std::string>& feats,
         const std::string& pad, std::uint64_t seed) {
        const CloudView cloud = cloud_view(points, "points");
        const PillarOptions o = pillar_options(xr, yr, zr, grid, K, N, feats, pad);
        o.check(cloud.cols);
        TokenArrays out(std::nullopt, K, N, o.num_features());
        TokensView view = out.view();
        {
          py::gil_scoped_release release;
          pillar_group(cloud, o, seed, view);
        }
        return out.as_tuple();
      },
      py::arg("points"), py::arg("x_range"), py::arg("y_range"), py::arg("z_range"), py::arg("grid"),
      py::arg("num_pillars"), py::arg("points_per_pillar"), py::arg("features"), py::arg("pad"), py::arg("seed"),
      "PillarGroup of one (M, C) cloud -> (points, centers, cells, counts, mask).");

  m.def(
      "pillar_group_batch",
      [](const std::vector<py::array>& clouds, std::tuple<double, double> xr, std::tuple<double, double> yr,
         std::tuple<double, double> zr, std::tuple<int, int> grid, int K, int N, const std::vector<std::string>& feats,
         const std::string& pad, const std::vector<std::uint64_t>& seeds, int num_threads) {
        std::vector<CloudView> views;
        views.reserve(clouds.size());
        for (std::size_t i = 0; i < clouds.size(); ++i)
          views.push_back(cloud_view(clouds[i], ("clouds[" + std::to_string(i) + "]").c_str()));
        const PillarOptions o = pillar_options(xr, yr, zr, grid, K, N, feats, pad);
        check_batch(views, o, seeds);  // before allocating B x K x N x F
        TokenArrays out(py::ssize_t(clouds.size()), K, N, o.num_features());
        TokensView view = out.view();
        {
          py::gil_scoped_release release;
          pillar_group_batch(views, o, seeds, num_threads, view);
        }
        return out.as_tuple();
      },
      py::arg("clouds"), py::arg("x_range"), py::arg("y_range"), py::arg("z_range"), py::arg("grid"),
      py::arg("num_pillars"), py::arg("points_per_pillar"), py::arg("features"), py::arg("pad"), py::arg("seeds"),
      py::arg("num_threads"), "PillarGroup of a list of clouds in parallel -> batched arrays.");

  m.def(
      "fps_knn_group",
      [](const py::array& points, int G, int S, std::optional<std::uint64_t> seed) {
        const CloudView cloud = cloud_view(points, "points");
        FpsKnnOptions o;
        o.num_groups = G;
        o.group_size = S;
        o.check();
        TokenArrays out(std::nullopt, G, S, 3);
        TokensView view = out.view();
        {
          py::gil_scoped_release release;
          fps_knn_group(cloud, o, seed, view);
        }
        return out.as_tuple();
      },
      py::arg("points"), py::arg("num_groups"), py::arg("group_size"), py::arg("seed"),
      "Uni3D grouping (FPS centres + KNN) -> (points, centers, cells, counts, mask).");

  m.def(
      "read_pcd",
      [](const std::string& path, bool as_double) -> py::tuple {
        if (as_double) {
          PointTable<double> t;
          {
            py::gil_scoped_release release;
            t = read_pcd<double>(path);
          }
          return table_to_python(std::move(t));
        }
        PointTable<float> t;
        {
          py::gil_scoped_release release;
          t = read_pcd<float>(path);
        }
        return table_to_python(std::move(t));
      },
      py::arg("path"), py::arg("as_double"), "PCD file -> ((M, F) array, field names).");

  m.def(
      "write_pcd",
      [](const std::string& path, const py::array& values, const std::vector<std::string>& names,
         const std::vector<std::tuple<char, int>>& types, const std::string& encoding) {
        const CloudView v = cloud_view(values, "values", /*need_xyz=*/false);
        std::vector<PcdType> t;
        for (const auto& [kind, size] : types) t.push_back({kind, size});
        const PcdEncoding e = parse_pcd_encoding(encoding);
        py::gil_scoped_release release;
        write_pcd(path, v, names, t, e);
      },
      py::arg("path"), py::arg("values"), py::arg("names"), py::arg("types"), py::arg("encoding"),
      "Write an (M, F) array as a PCD file through PCL.");

  m.def(
      "read_bin",
      [](const std::string& path, int cols) {
        PointTable<float> t;
        {
          py::gil_scoped_release release;
          t = read_bin(path, cols);
        }
        return adopt(std::move(t.values), {py::ssize_t(t.rows), py::ssize_t(t.cols)});
      },
      py::arg("path"), py::arg("cols"), "Headerless little-endian float32 file -> (M, cols) array.");
}

}  // namespace mojito::bind
