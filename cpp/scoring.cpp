// Bindings of the NAVSIM scorer (src/scoring): numpy <-> C++ conversion and GIL release, nothing else (about
// 500 lines: one converter per field of the Scene and of the result dicts).
// Every check of the values and every algorithm is in src/ (validation.hpp and the rooms it names); here
// only dtypes and shapes are checked, because only here do they exist.
//
// Arrays: real-number arrays (float, int, uint) are accepted and converted to the C++ type; bool, complex,
// string and object arrays raise TypeError rather than being cast. A `Scene` copies each array once into
// its own storage (memcpy of the dense buffer); a PreparedScene shares that Scene, never copies it.
// Trajectories are read in place (a row-major Eigen map over the numpy buffer) while scoring, with the GIL
// released: as with any such consumer, other Python threads must not write to that array meanwhile (a
// value that turns non-finite is still caught, by the check of the simulated states).
//
// About 500 lines, over the usual 400: the scorer's whole Python face (Scene conversion, result dicts, and
// the kernels exposed for the differential tests) is this one file; none of it is an algorithm.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <array>
#include <cstring>
#include <memory>
#include <string>
#include <type_traits>

#include "bindings.hpp"
#include "scoring/batch.hpp"
#include "scoring/savgol.hpp"
#include "scoring/scorer.hpp"

namespace py = pybind11;
namespace sc = mojito::scoring;

namespace {

template <class T>
using Arr = py::array_t<T, py::array::c_style | py::array::forcecast>;

/// `value` as a dense C-order numpy array of T. Accepted kinds: real numbers for floating T, integers for
/// integral T, booleans for bool; anything else (complex, strings, objects, non-arrays) is a TypeError.
template <class T>
Arr<T> typed(const py::handle& value, const char* name) {
  if (Arr<T>::check_(value)) return py::reinterpret_borrow<Arr<T>>(value);  // already dense T: as it is
  py::array a = py::array::ensure(value);
  if (!a) throw py::type_error(std::string(name) + ": expected an array, got " + Py_TYPE(value.ptr())->tp_name);
  const char kind = a.dtype().kind();
  const bool ok = std::is_same_v<T, bool> ? kind == 'b'
                  : std::is_floating_point_v<T> ? (kind == 'f' || kind == 'i' || kind == 'u')
                                                : (kind == 'i' || kind == 'u');
  if (!ok)
    throw py::type_error(std::string(name) + ": expected " +
                         (std::is_same_v<T, bool> ? "booleans" : std::is_floating_point_v<T> ? "real numbers" : "integers") +
                         ", got dtype " + py::str(a.dtype()).cast<std::string>());
  Arr<T> out = Arr<T>::ensure(a);
  if (!out) throw py::type_error(std::string(name) + ": cannot convert dtype " + py::str(a.dtype()).cast<std::string>());
  return out;
}

/// Checks ndim and the dimensions given as >= 0 (ValueError naming the argument and the shape it got).
template <class T>
const Arr<T>& shaped(const Arr<T>& a, std::initializer_list<py::ssize_t> shape, const char* name) {
  bool ok = a.ndim() == static_cast<py::ssize_t>(shape.size());
  py::ssize_t i = 0;
  for (py::ssize_t s : shape) {
    ok = ok && (s < 0 || a.shape(i) == s);
    ++i;
  }
  if (!ok) {
    std::string want = "(", got = "(";
    i = 0;
    for (py::ssize_t s : shape) want += (i++ ? ", " : "") + (s < 0 ? std::string("N") : std::to_string(s));
    for (py::ssize_t d = 0; d < a.ndim(); ++d) got += (d ? ", " : "") + std::to_string(a.shape(d));
    throw py::value_error(std::string(name) + ": expected shape " + want + "), got " + got + ")");
  }
  return a;
}

/// A dense array's elements copied into a vector of U (U laid out as `per` consecutive T).
template <class U, class T>
std::vector<U> copied(const Arr<T>& a, std::size_t per = 1) {
  static_assert(std::is_trivially_copyable_v<U>, "memcpy target");
  std::vector<U> out(static_cast<std::size_t>(a.size()) / per);
  if (!out.empty()) std::memcpy(static_cast<void*>(out.data()), a.data(), out.size() * sizeof(U));
  return out;
}

std::vector<sc::State> states_of(const py::handle& value, const char* name) {
  const auto a = typed<double>(value, name);
  return copied<sc::State>(shaped(a, {-1, sc::STATE_SIZE}, name), sc::STATE_SIZE);
}

std::vector<sc::Vec2> points_of(const py::handle& value, const char* name) {
  const auto a = typed<double>(value, name);
  return copied<sc::Vec2>(shaped(a, {-1, 2}, name), 2);
}

template <class T>
std::vector<T> vector_of(const py::handle& value, const char* name) {
  const auto a = typed<T>(value, name);
  return copied<T>(shaped(a, {-1}, name));
}

/// A PolygonSet from its three arrays; `prefix` names them as the keyword arguments (prefix_xy, ...).
sc::PolygonSet polygons_of(const py::handle& xy, const py::handle& rings, const py::handle& polys,
                           const std::string& prefix) {
  sc::PolygonSet s;
  s.xy = points_of(xy, (prefix + "_xy").c_str());
  s.ring_start = vector_of<std::int64_t>(rings, (prefix + "_ring_start").c_str());
  s.poly_ring_start = vector_of<std::int64_t>(polys, (prefix + "_poly_ring_start").c_str());
  return s;
}

/// (T, 3) poses, read in place by the returned map (valid while `a` lives).
Eigen::Map<const sc::PoseMatrix> poses_view(const Arr<double>& a, py::ssize_t first_row, py::ssize_t rows) {
  return {a.data() + 3 * first_row, rows, 3};
}

sc::Version version_of(int v) {
  if (v != 1 && v != 2) throw py::value_error("version must be 1 or 2, got " + std::to_string(v));
  return v == 1 ? sc::Version::V1 : sc::Version::V2;
}

sc::IndexOptions index_of(int index_cells, bool map_index) {
  return {map_index ? sc::MapIndex::Region::kMap : sc::MapIndex::Region::kNone, index_cells};
}

/// The keyword arguments of Scene(...), named as the Python ScoringScene's fields; the last four are optional.
enum SceneArg : int {
  kOriginal, kTimepoint, kEgo, kPdmStates, kPdmTimes, kTrackTypes, kTrackIsAgent, kTrackVelocity, kNumSteps,
  kBoxStep, kBoxTrack, kBoxCorners, kMapXy, kMapRings, kMapPolys, kMapLayers, kMapIds, kRouteLaneIds, kCenterline,
  kRedXy, kRedRings, kRedPolys, kRedStep, kHumanTrajectory, kHumanInterval, kPastStates, kPastTimes, kNumSceneArgs
};  // clang-format off
constexpr const char* kSceneArgNames[kNumSceneArgs] = {
    "original", "timepoint_us", "ego_state", "pdm_states", "pdm_times_us", "track_types", "track_is_agent",
    "track_velocity", "num_steps", "box_step", "box_track", "box_corners", "map_xy", "map_ring_start",
    "map_poly_ring_start", "map_layers", "map_ids", "route_lane_ids", "centerline", "red_xy", "red_ring_start",
    "red_poly_ring_start", "red_light_step", "human_trajectory", "human_interval", "past_states", "past_times_us"};
constexpr int kFirstOptional = kHumanTrajectory;

/// The names as interned Python strings, made once (under the GIL) and never released, as ResultKeys below:
/// reading the keyword dict then costs one probe with a cached hash per argument.
const std::array<py::handle, kNumSceneArgs>& scene_arg_names() {
  static const auto names = [] {
    std::array<py::handle, kNumSceneArgs> out;
    for (int i = 0; i < kNumSceneArgs; ++i) out[i] = py::handle(PyUnicode_InternFromString(kSceneArgNames[i]));
    return out;
  }();
  return names;
}

/// The Scene from keyword arguments (TypeError for a missing, unknown or non-numeric one; optional ones may
/// be None or absent).
std::shared_ptr<sc::Scene> make_scene(const py::kwargs& kwargs) {
  const auto& names = scene_arg_names();
  std::array<py::handle, kNumSceneArgs> a;
  Py_ssize_t found = 0;
  for (int i = 0; i < kNumSceneArgs; ++i) {
    PyObject* v = PyDict_GetItemWithError(kwargs.ptr(), names[i].ptr());  // borrowed
    if (!v && PyErr_Occurred()) throw py::error_already_set();
    if (v) a[i] = v, ++found;
    else if (i < kFirstOptional) throw py::type_error(std::string("Scene() missing keyword argument '") + kSceneArgNames[i] + "'");
  }
  if (found != PyDict_Size(kwargs.ptr()))
    for (auto item : kwargs)
      if (std::find(std::begin(kSceneArgNames), std::end(kSceneArgNames), py::str(item.first).cast<std::string>()) ==
          std::end(kSceneArgNames))
        throw py::type_error("Scene() got an unexpected keyword argument '" + py::str(item.first).cast<std::string>() + "'");
  const auto given = [&](int i) { return a[i] && !a[i].is_none(); };

  auto s = std::make_shared<sc::Scene>();
  s->original = a[kOriginal].cast<bool>();
  s->t0_us = a[kTimepoint].cast<std::int64_t>();
  const auto ego = typed<double>(a[kEgo], "ego_state");
  std::memcpy(s->ego.data(), shaped(ego, {sc::STATE_SIZE}, "ego_state").data(), sizeof(sc::State));
  s->pdm_states = states_of(a[kPdmStates], "pdm_states");
  s->pdm_times_us = vector_of<std::int64_t>(a[kPdmTimes], "pdm_times_us");
  s->track_type = vector_of<std::int8_t>(a[kTrackTypes], "track_types");
  s->track_is_agent = copied<std::uint8_t>(shaped(typed<bool>(a[kTrackIsAgent], "track_is_agent"), {-1}, "track_is_agent"));
  s->track_velocity = points_of(a[kTrackVelocity], "track_velocity");
  s->num_steps = a[kNumSteps].cast<int>();
  const auto steps = typed<std::int32_t>(a[kBoxStep], "box_step");
  s->step_box_start = sc::step_offsets(shaped(steps, {-1}, "box_step").data(), steps.size(), s->num_steps, "box_step");
  s->box_track = vector_of<std::int32_t>(a[kBoxTrack], "box_track");
  const auto corners = typed<double>(a[kBoxCorners], "box_corners");
  s->box_corners = copied<std::array<sc::Vec2, 4>>(shaped(corners, {-1, 4, 2}, "box_corners"), 8);
  s->map = polygons_of(a[kMapXy], a[kMapRings], a[kMapPolys], "map");
  s->map_layer = vector_of<std::int8_t>(a[kMapLayers], "map_layers");
  s->map_on_route = sc::route_flags(s->map_layer, a[kMapIds].cast<std::vector<std::string>>(),
                                    a[kRouteLaneIds].cast<std::vector<std::string>>());
  const auto line = typed<double>(a[kCenterline], "centerline");
  if (line.ndim() != 2 || line.shape(1) < 2) throw py::value_error("centerline: expected (C, 2) points or (C, 3) poses");
  const auto rows = line.unchecked<2>();
  s->centerline.resize(static_cast<std::size_t>(line.shape(0)));
  for (py::ssize_t i = 0; i < line.shape(0); ++i) s->centerline[i] = {rows(i, 0), rows(i, 1)};
  s->red_lights = polygons_of(a[kRedXy], a[kRedRings], a[kRedPolys], "red");
  const auto red_steps = typed<std::int32_t>(a[kRedStep], "red_light_step");
  s->step_red_start =
      sc::step_offsets(shaped(red_steps, {-1}, "red_light_step").data(), red_steps.size(), s->num_steps, "red_light_step");
  if (given(kHumanTrajectory)) {
    const auto h = typed<double>(a[kHumanTrajectory], "human_trajectory");
    shaped(h, {-1, 3}, "human_trajectory");
    s->human_poses = poses_view(h, 0, h.shape(0));
  }
  if (given(kHumanInterval)) s->human_interval = a[kHumanInterval].cast<double>();
  if (given(kPastStates)) s->past_states = states_of(a[kPastStates], "past_states");
  if (given(kPastTimes)) s->past_times_us = vector_of<std::int64_t>(a[kPastTimes], "past_times_us");
  return s;
}

/// The result dicts' keys as interned Python strings, made once (under the GIL) and never changed: each
/// call then skips creating and hashing some 40 str objects.
struct ResultKeys {
  py::handle nc, dac, ddc, tlc, ep, ttc, lk, hc, comfort, prod, pdm_score, score, progress_raw, pdm_progress_raw,
      first_collision, first_ttc, human_filtered, no_filter, human, states;
};

const ResultKeys& result_keys() {
  static const ResultKeys keys = [] {
    // interned strings owned by the interpreter for its whole life (never released)
    auto k = [](const char* s) { return py::handle(PyUnicode_InternFromString(s)); };
    return ResultKeys{k("no_at_fault_collisions"), k("drivable_area_compliance"), k("driving_direction_compliance"),
                      k("traffic_light_compliance"), k("ego_progress"), k("time_to_collision_within_bound"),
                      k("lane_keeping"), k("history_comfort"), k("comfort"), k("multiplicative_metrics_prod"),
                      k("pdm_score"), k("score"), k("progress_raw"), k("pdm_progress_raw"), k("first_collision_idx"),
                      k("first_ttc_idx"), k("human_filtered"), k("no_filter"), k("human"), k("simulated_states")};
  }();
  return keys;
}

Arr<double> states_array(const sc::Trajectory& t) {
  Arr<double> a({static_cast<py::ssize_t>(t.size()), static_cast<py::ssize_t>(sc::STATE_SIZE)});
  if (!t.empty()) std::memcpy(a.mutable_data(), t.data(), t.size() * sizeof(sc::State));
  return a;
}

py::dict metrics_dict(const sc::ProposalMetrics& m) {
  const ResultKeys& k = result_keys();
  py::dict d;
  d[k.nc] = m.nc;
  d[k.dac] = m.dac;
  d[k.ddc] = m.ddc;
  d[k.tlc] = m.tlc;
  d[k.ttc] = m.ttc;
  d[k.lk] = m.lk;
  d[k.hc] = m.hc;
  d[k.comfort] = m.comfort;
  d[k.progress_raw] = m.progress_raw;
  return d;
}

/// full = false: the scalar columns only (no diagnostics sub-dicts, no simulated-states array).
py::dict result_dict(const sc::Result& r, bool full = true) {
  const ResultKeys& k = result_keys();
  py::dict d;
  d[k.nc] = r.nc;
  d[k.dac] = r.dac;
  d[k.ddc] = r.ddc;
  d[k.tlc] = r.tlc;
  d[k.ep] = r.ep;
  d[k.ttc] = r.ttc;
  d[k.lk] = r.lk;
  d[k.hc] = r.hc;
  d[k.comfort] = r.comfort;
  d[k.prod] = r.multiplicative_prod;
  d[k.pdm_score] = r.pdm_score;
  d[k.score] = r.score;
  if (!full) return d;
  d[k.progress_raw] = r.progress_raw;
  d[k.pdm_progress_raw] = r.pdm_progress_raw;
  d[k.first_collision] = r.first_collision;
  d[k.first_ttc] = r.first_ttc;
  d[k.human_filtered] = r.human_filtered;
  d[k.no_filter] = metrics_dict(r.raw);
  d[k.human] = metrics_dict(r.human);
  d[k.states] = states_array(r.states);
  return d;
}

/// (T, 3) trajectory poses as float64 (TypeError / ValueError on dtype / shape).
Arr<double> trajectory_of(const py::handle& value, const char* name) {
  const auto a = typed<double>(value, name);
  shaped(a, {-1, 3}, name);
  return a;
}

std::shared_ptr<sc::PreparedScene> make_prepared(const std::shared_ptr<sc::Scene>& scene, int version, int index_cells,
                                                 bool map_index) {
  const sc::Version v = version_of(version);
  py::gil_scoped_release release;
  return std::make_shared<sc::PreparedScene>(scene, v, index_of(index_cells, map_index));
}

/// A PreparedScene and the result dict of its first proposal (one map pass for the reference and the proposal).
py::tuple prepare_and_score(const std::shared_ptr<sc::Scene>& scene, int version, int index_cells, bool map_index,
                            const py::handle& poses, double interval, bool full) {
  const sc::Version v = version_of(version);
  const auto p = trajectory_of(poses, "trajectory");
  std::shared_ptr<sc::PreparedScene> prepared;
  sc::Result r;
  {
    py::gil_scoped_release release;
    prepared = std::make_shared<sc::PreparedScene>(scene, v, index_of(index_cells, map_index),
                                                   poses_view(p, 0, p.shape(0)), interval, r);
  }
  return py::make_tuple(std::move(prepared), result_dict(r, full));
}

}  // namespace

namespace mojito::bind {

void scoring(py::module_& m) {
  py::class_<sc::Scene, std::shared_ptr<sc::Scene>>(
      m, "Scene",
      "One scene's arrays in C++ (private: use mojito.scoring.prepare). Validated when a PreparedScene is built.")
      .def(py::init(&make_scene),
           "Scene(*, original, timepoint_us, ego_state, pdm_states, pdm_times_us, track_types, track_is_agent, "
           "track_velocity, num_steps, box_step, box_track, box_corners, map_xy, map_ring_start, map_poly_ring_start, "
           "map_layers, map_ids, route_lane_ids, centerline, red_xy, red_ring_start, red_poly_ring_start, "
           "red_light_step, human_trajectory=None, human_interval=0.5, past_states=None, past_times_us=None)")
      .def_property_readonly("num_steps", [](const sc::Scene& s) { return s.num_steps; })
      .def_property_readonly("num_map_polygons", [](const sc::Scene& s) { return s.map.size(); });

  py::class_<sc::PreparedScene, std::shared_ptr<sc::PreparedScene>>(
      m, "PreparedScene",
      "A scene ready for scoring (private: use mojito.scoring.prepare); immutable, thread-safe")
      .def(py::init(&make_prepared), py::arg("scene"), py::arg("version"), py::arg("index_cells") = 64,
           py::arg("map_index") = true)
      .def(
          "score",
          [](const sc::PreparedScene& self, const py::handle& poses, double interval, bool full) {
            const auto p = trajectory_of(poses, "trajectory");
            sc::Result r;
            {
              py::gil_scoped_release release;
              r = self.score(poses_view(p, 0, p.shape(0)), interval);
            }
            return result_dict(r, full);
          },
          py::arg("poses"), py::arg("interval"), py::arg("full") = true,
          "Scores one (T, 3) trajectory; returns a dict of sub-metrics (full = false: the official columns only)")
      .def(
          "score_many",
          [](const sc::PreparedScene& self, const py::handle& poses, double interval, int num_threads) {
            const auto p = typed<double>(poses, "trajectories");
            shaped(p, {-1, -1, 3}, "trajectories");
            const py::ssize_t k = p.shape(0), t = p.shape(1);
            constexpr auto nc = static_cast<py::ssize_t>(sc::kRowColumns.size());
            Arr<double> table({k, nc});
            {
              py::gil_scoped_release release;
              sc::score_rows(self, poses_view(p, 0, k * t), t, interval, num_threads, table.mutable_data());
            }
            py::dict d;
            for (py::ssize_t c = 0; c < nc; ++c) d[sc::kRowColumns[c]] = table[py::make_tuple(py::slice(0, k, 1), c)];
            return d;
          },
          py::arg("poses"), py::arg("interval"), py::arg("num_threads") = 0,
          "Scores K trajectories (K, T, 3) in parallel; returns a dict of (K,) arrays")
      .def_property_readonly("pdm_simulated_states", [](const sc::PreparedScene& s) { return states_array(s.pdm_simulated()); })
      .def_property_readonly("human_simulated_states", [](const sc::PreparedScene& s) { return states_array(s.human_simulated()); })
      .def_property_readonly(
          "pdm_metrics", [](const sc::PreparedScene& s) { return metrics_dict(s.pdm_metrics()); },
          "PDM-Closed's NC, DAC, DDC, TLC and raw progress (the metrics of its EP normalisation)")
      .def_property_readonly("has_map_grid", &sc::PreparedScene::has_map_grid,
                             "Whether map queries use the grid (else the edge walk: the same answers)");

  m.def("prepare_and_score", &prepare_and_score, py::arg("scene"), py::arg("version"), py::arg("index_cells"),
        py::arg("map_index"), py::arg("poses"), py::arg("interval"), py::arg("full"),
        "PreparedScene(scene, version, index_cells, map_index) and its score(poses, interval, full), as (prepared, "
        "result dict); the reference and the first proposal share one pass over the map");

  m.def(
      "score_scenes",
      [](const std::vector<std::shared_ptr<sc::PreparedScene>>& scenes, const std::vector<py::object>& poses,
         double interval, int num_threads) {
        std::vector<Arr<double>> arrays;
        std::vector<Eigen::Map<const sc::PoseMatrix>> views;
        arrays.reserve(poses.size()), views.reserve(poses.size());
        for (const auto& p : poses) {
          arrays.push_back(trajectory_of(p, "trajectory"));
          views.push_back(poses_view(arrays.back(), 0, arrays.back().shape(0)));
        }
        std::vector<const sc::PreparedScene*> raw;
        for (const auto& s : scenes) raw.push_back(s.get());
        std::vector<sc::Result> results;
        {
          py::gil_scoped_release release;
          results = sc::score_each(raw, views, interval, num_threads);
        }
        py::list out;
        for (const auto& r : results) out.append(result_dict(r));
        return out;
      },
      py::arg("scenes"), py::arg("trajectories"), py::arg("interval"), py::arg("num_threads") = 0,
      "Scores one trajectory per prepared scene, in parallel");

  m.def(
      "extended_comfort",
      [](const py::handle& now, const py::handle& prev, double dt_s) {
        return sc::extended_comfort(states_of(now, "now"), states_of(prev, "previous"), dt_s);
      },
      py::arg("now"), py::arg("previous"), py::arg("dt_s"),
      "Two-frame extended comfort (1 or 0) of simulated states of frames dt_s apart");

  m.def("extended_comfort_shift", &sc::extended_comfort_shift, py::arg("dt_s"),
        "The overlap shift (0.1 s samples) of two frames dt_s apart for extended comfort; 0: NAVSIM cannot pair them");

  m.def(
      "comfort_checks",
      [](const py::handle& states, int version) {
        const auto s = states_of(states, "states");
        if (s.size() < 8) throw py::value_error("comfort needs at least 8 states, got " + std::to_string(s.size()));
        return sc::comfort_checks(s, version_of(version));
      },
      py::arg("states"), py::arg("version"),
      "The six comfort checks [lon acc, lat acc, jerk, lon jerk, yaw acc, yaw rate] of states at 0.1 s");

  m.def(
      "savgol_filter",
      [](const py::handle& x, int window, int polyorder, int deriv, double delta) {
        const auto a = typed<double>(x, "x");
        shaped(a, {-1}, "x");
        const int n = static_cast<int>(a.size());
        if (window > n) throw py::value_error("window longer than the series");
        const sc::SavgolFilter f(window, polyorder, deriv, delta);
        Arr<double> y(n);
        f.apply(a.data(), y.mutable_data(), n);
        return y;
      },
      py::arg("x"), py::arg("window_length"), py::arg("polyorder"), py::arg("deriv") = 0, py::arg("delta") = 1.0,
      "Savitzky-Golay filter with scipy.signal.savgol_filter(mode='interp') semantics");

  m.def(
      "simulate",
      [](const py::handle& reference, const py::handle& initial) {
        const auto ref = states_of(reference, "reference");
        const auto a = typed<double>(initial, "initial");
        std::vector<sc::State> init(1);
        std::memcpy(init[0].data(), shaped(a, {sc::STATE_SIZE}, "initial").data(), sizeof(sc::State));
        sc::validate_states(ref, "reference");
        sc::validate_states(init, "initial");
        sc::Trajectory out;
        {
          py::gil_scoped_release release;
          out = sc::simulate(ref, init[0]);
        }
        return states_array(out);
      },
      py::arg("reference"), py::arg("initial"), "LQR tracker + kinematic bicycle over a 10 Hz reference");

  m.def(
      "polygons_intersect",
      [](const py::handle& a, const py::handle& b_xy, const py::handle& b_rings) {
        sc::PolygonSet pa;
        pa.xy = points_of(a, "a");
        pa.ring_start = {0, static_cast<std::int64_t>(pa.xy.size())};
        pa.poly_ring_start = {0, 1};
        sc::PolygonSet pb;
        pb.xy = points_of(b_xy, "b");
        pb.ring_start = vector_of<std::int64_t>(b_rings, "b_ring_start");
        pb.poly_ring_start = {0, static_cast<std::int64_t>(pb.ring_start.size()) - 1};
        sc::validate_polygons(pa, "a");
        sc::validate_polygons(pb, "b");
        return sc::intersects(pa.xy.data(), pa.xy.size(), sc::box_of(pa.xy.data(), pa.xy.size()), pb.view(0));
      },
      py::arg("a"), py::arg("b_xy"), py::arg("b_ring_start"),
      "Whether simple polygon a and polygon b (rings in b_xy split at b_ring_start) share a point");

  m.def(
      "points_in_polygon",
      [](const py::handle& pts, const py::handle& xy, const py::handle& rings) {
        const auto p = points_of(pts, "points");
        sc::validate_points(p.data(), p.size(), "points");
        sc::PolygonSet set;
        set.xy = points_of(xy, "polygon");
        set.ring_start = vector_of<std::int64_t>(rings, "ring_start");
        set.poly_ring_start = {0, static_cast<std::int64_t>(set.ring_start.size()) - 1};
        sc::validate_polygons(set, "polygon");
        const sc::PolygonView v = set.view(0);
        Arr<int> out(static_cast<py::ssize_t>(p.size()));
        for (std::size_t i = 0; i < p.size(); ++i) out.mutable_data()[i] = v.locate(p[i]);
        return out;
      },
      py::arg("points"), py::arg("xy"), py::arg("ring_start"),
      "Location of each point: 1 interior, 0 boundary, -1 exterior");

  m.def(
      "polyline_project",
      [](const py::handle& line, const py::handle& pts) {
        auto vertices = points_of(line, "line");
        const auto p = points_of(pts, "points");
        if (vertices.empty()) throw py::value_error("line needs at least one vertex");
        sc::validate_points(vertices.data(), vertices.size(), "line");
        sc::validate_points(p.data(), p.size(), "points");
        const sc::Polyline pl(std::move(vertices));
        Arr<double> proj(static_cast<py::ssize_t>(p.size())), dist(static_cast<py::ssize_t>(p.size()));
        for (std::size_t i = 0; i < p.size(); ++i) {
          proj.mutable_data()[i] = pl.project(p[i]);
          dist.mutable_data()[i] = pl.distance(p[i]);
        }
        return py::make_tuple(proj, dist);
      },
      py::arg("line"), py::arg("points"), "(shapely project, distance) of points on a polyline");
}

}  // namespace mojito::bind
