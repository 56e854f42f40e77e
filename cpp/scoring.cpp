// Bindings of the NAVSIM scorer (src/scoring): argument checks, numpy <-> C++ conversion, GIL release.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <string>

#include "bindings.hpp"
#include "common/parallel.hpp"
#include "scoring/savgol.hpp"
#include "scoring/scorer.hpp"

namespace py = pybind11;
namespace sc = mojito::scoring;

namespace {

template <class T>
using Arr = py::array_t<T, py::array::c_style | py::array::forcecast>;

template <class T>
Arr<T> checked(const Arr<T>& a, std::initializer_list<py::ssize_t> shape, const char* name) {
  if (a.ndim() != static_cast<py::ssize_t>(shape.size()))
    throw py::value_error(std::string(name) + ": expected " + std::to_string(shape.size()) + " dimensions, got " +
                          std::to_string(a.ndim()));
  py::ssize_t i = 0;
  for (py::ssize_t s : shape) {
    if (s >= 0 && a.shape(i) != s)
      throw py::value_error(std::string(name) + ": dimension " + std::to_string(i) + " must be " + std::to_string(s) +
                            ", got " + std::to_string(a.shape(i)));
    ++i;
  }
  return a;
}

std::vector<sc::State> states_of(const Arr<double>& a, const char* name) {
  checked(a, {-1, sc::STATE_SIZE}, name);
  std::vector<sc::State> out(static_cast<std::size_t>(a.shape(0)));
  const double* p = a.data();
  for (std::size_t i = 0; i < out.size(); ++i)
    for (int j = 0; j < sc::STATE_SIZE; ++j) out[i][j] = p[i * sc::STATE_SIZE + j];
  return out;
}

template <class T>
std::vector<T> vec_of(const Arr<T>& a) {
  return std::vector<T>(a.data(), a.data() + a.size());
}

std::vector<sc::Vec2> points_of(const Arr<double>& a, const char* name) {
  checked(a, {-1, 2}, name);
  std::vector<sc::Vec2> out(static_cast<std::size_t>(a.shape(0)));
  for (std::size_t i = 0; i < out.size(); ++i) out[i] = {a.data()[2 * i], a.data()[2 * i + 1]};
  return out;
}

sc::PolygonSet polygons_of(const Arr<double>& xy, const Arr<std::int64_t>& rings, const Arr<std::int64_t>& polys,
                           const char* name) {
  sc::PolygonSet s;
  s.xy = points_of(xy, name);
  s.ring_start = vec_of(rings);
  s.poly_ring_start = vec_of(polys);
  if (s.ring_start.empty() || s.ring_start.front() != 0 || s.ring_start.back() != static_cast<std::int64_t>(s.xy.size()))
    throw py::value_error(std::string(name) + ": ring offsets must run from 0 to the vertex count");
  for (std::size_t i = 0; i + 1 < s.ring_start.size(); ++i)
    if (s.ring_start[i + 1] - s.ring_start[i] < 3) throw py::value_error(std::string(name) + ": a ring has < 3 vertices");
  if (s.poly_ring_start.empty() || s.poly_ring_start.front() != 0 ||
      s.poly_ring_start.back() != static_cast<std::int64_t>(s.ring_start.size() - 1))
    throw py::value_error(std::string(name) + ": polygon offsets must run from 0 to the ring count");
  for (std::size_t i = 0; i + 1 < s.poly_ring_start.size(); ++i)
    if (s.poly_ring_start[i + 1] <= s.poly_ring_start[i]) throw py::value_error(std::string(name) + ": empty polygon");
  return s;
}

std::vector<std::array<double, 3>> poses_of(const double* p, py::ssize_t t) {
  std::vector<std::array<double, 3>> out(static_cast<std::size_t>(t));
  for (py::ssize_t i = 0; i < t; ++i) {
    out[i] = {p[3 * i], p[3 * i + 1], p[3 * i + 2]};
    for (double v : out[i])
      if (!std::isfinite(v)) throw py::value_error("trajectory holds NaN or infinite values");
  }
  return out;
}

Arr<double> states_array(const sc::Trajectory& t) {
  Arr<double> a({static_cast<py::ssize_t>(t.size()), static_cast<py::ssize_t>(sc::STATE_SIZE)});
  double* p = a.mutable_data();
  for (std::size_t i = 0; i < t.size(); ++i)
    for (int j = 0; j < sc::STATE_SIZE; ++j) p[i * sc::STATE_SIZE + j] = t[i][j];
  return a;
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

/// Column order of the arrays returned by score_many.
const char* const kColumns[] = {"no_at_fault_collisions", "drivable_area_compliance", "driving_direction_compliance",
                                "traffic_light_compliance", "ego_progress", "time_to_collision_within_bound",
                                "lane_keeping", "history_comfort", "comfort", "multiplicative_metrics_prod",
                                "pdm_score", "score", "progress_raw"};

void fill_row(const sc::Result& r, double* row) {
  const double v[] = {r.nc, r.dac, r.ddc, r.tlc, r.ep, r.ttc, r.lk, r.hc, r.comfort, r.multiplicative_prod,
                      r.pdm_score, r.score, r.progress_raw};
  for (std::size_t i = 0; i < std::size(v); ++i) row[i] = v[i];
}

/// CSR offsets (num_steps + 1) of items tagged with ascending steps in [0, num_steps).
std::vector<std::int64_t> step_offsets(const Arr<std::int32_t>& step, int num_steps, const char* name) {
  checked(step, {-1}, name);
  std::vector<std::int64_t> start(static_cast<std::size_t>(num_steps) + 1, 0);
  const std::int32_t* p = step.data();
  for (py::ssize_t i = 0; i < step.size(); ++i) {
    if (p[i] < 0 || p[i] >= num_steps || (i > 0 && p[i] < p[i - 1]))
      throw py::value_error(std::string(name) + " must be ascending within [0, num_steps)");
    ++start[static_cast<std::size_t>(p[i]) + 1];
  }
  for (int k = 0; k < num_steps; ++k) start[k + 1] += start[k];
  return start;
}

sc::Scene make_scene(
    int version, bool original, std::int64_t t0_us, const Arr<double>& ego, const Arr<double>& pdm_states,
    const Arr<std::int64_t>& pdm_times, const Arr<std::int8_t>& track_type, const Arr<bool>& track_is_agent,
    const Arr<double>& track_velocity, int num_steps, const Arr<std::int32_t>& box_step,
    const Arr<std::int32_t>& box_track, const Arr<double>& box_corners, const Arr<double>& map_xy,
    const Arr<std::int64_t>& map_rings, const Arr<std::int64_t>& map_polys, const Arr<std::int8_t>& map_layer,
    const std::vector<std::string>& map_ids, const std::vector<std::string>& route_lane_ids,
    const Arr<double>& centerline, const Arr<double>& red_xy, const Arr<std::int64_t>& red_rings,
    const Arr<std::int64_t>& red_polys, const Arr<std::int32_t>& red_light_step, const Arr<double>& human_poses,
    double human_interval, const Arr<double>& past_states, const Arr<std::int64_t>& past_times) {
  if (version != 1 && version != 2) throw py::value_error("version must be 1 or 2");
  sc::Scene s;
  s.version = version == 1 ? sc::Version::V1 : sc::Version::V2;
  s.original = original;
  s.t0_us = t0_us;
  checked(ego, {sc::STATE_SIZE}, "ego_state");
  for (int j = 0; j < sc::STATE_SIZE; ++j) s.ego[j] = ego.data()[j];
  s.pdm_states = states_of(pdm_states, "pdm_states");
  s.pdm_times_us = vec_of(pdm_times);
  if (s.pdm_times_us.size() != s.pdm_states.size() || s.pdm_states.size() < 2)
    throw py::value_error("pdm_states / pdm_times_us: need >= 2 states with one time each");
  const std::size_t na = static_cast<std::size_t>(track_type.size());
  s.track_type.assign(track_type.data(), track_type.data() + na);
  s.track_is_agent.assign(track_is_agent.data(), track_is_agent.data() + track_is_agent.size());
  s.track_velocity = points_of(track_velocity, "track_velocity");
  if (s.track_is_agent.size() != na || s.track_velocity.size() != na)
    throw py::value_error("track arrays must have one row per track");
  if (num_steps < 1) throw py::value_error("num_steps must be positive");
  s.num_steps = num_steps;
  s.step_box_start = step_offsets(box_step, num_steps, "box_step");
  s.box_track = vec_of(box_track);
  checked(box_corners, {-1, 4, 2}, "box_corners");
  const std::size_t nb = static_cast<std::size_t>(box_corners.shape(0));
  if (s.box_track.size() != nb) throw py::value_error("box_track and box_corners differ in length");
  for (int t : s.box_track)
    if (t < 0 || static_cast<std::size_t>(t) >= na) throw py::value_error("box_track indexes outside the track table");
  if (s.step_box_start.back() != static_cast<std::int64_t>(nb)) throw py::value_error("box_step and box_corners differ in length");
  s.box_corners.resize(nb);
  for (std::size_t i = 0; i < nb; ++i)
    for (int c = 0; c < 4; ++c) s.box_corners[i][c] = {box_corners.data()[i * 8 + 2 * c], box_corners.data()[i * 8 + 2 * c + 1]};
  s.map = polygons_of(map_xy, map_rings, map_polys, "map polygons");
  s.map_layer.assign(map_layer.data(), map_layer.data() + map_layer.size());
  if (s.map_layer.size() != s.map.size() || map_ids.size() != s.map.size())
    throw py::value_error("map_layer / map_ids need one entry per map polygon");
  // on route: a lane or lane connector whose id is a route lane id
  std::vector<const std::string*> route;
  for (const auto& id : route_lane_ids) route.push_back(&id);
  auto less = [](const std::string* a, const std::string* b) { return *a < *b; };
  std::sort(route.begin(), route.end(), less);
  s.map_on_route.resize(s.map.size());
  for (std::size_t p = 0; p < s.map.size(); ++p) {
    const int l = s.map_layer[p];
    s.map_on_route[p] = (l == sc::layer::LANE || l == sc::layer::LANE_CONNECTOR) &&
                        std::binary_search(route.begin(), route.end(), &map_ids[p], less);
  }
  if (centerline.ndim() != 2 || centerline.shape(1) < 2)
    throw py::value_error("centerline: expected (C, 2) points or (C, 3) poses");
  s.centerline.resize(static_cast<std::size_t>(centerline.shape(0)));
  const py::ssize_t cw = centerline.shape(1);
  for (std::size_t i = 0; i < s.centerline.size(); ++i) s.centerline[i] = {centerline.data()[cw * i], centerline.data()[cw * i + 1]};
  if (s.centerline.size() < 2) throw py::value_error("centerline needs >= 2 points");
  s.red_lights = polygons_of(red_xy, red_rings, red_polys, "red-light polygons");
  s.step_red_start = step_offsets(red_light_step, num_steps, "red_light_step");
  if (s.step_red_start.back() != static_cast<std::int64_t>(s.red_lights.size()))
    throw py::value_error("red_light_step needs one entry per red-light polygon");
  checked(human_poses, {-1, 3}, "human_trajectory");
  s.human_poses = poses_of(human_poses.data(), human_poses.shape(0));
  if (!(human_interval > 0.0)) throw py::value_error("human_interval must be positive");
  s.human_interval = human_interval;
  s.past_states = states_of(past_states, "past_states");
  s.past_times_us = vec_of(past_times);
  if (s.past_times_us.size() != s.past_states.size()) throw py::value_error("past_states / past_times_us differ in length");
  return s;
}

// the scene arguments of the PreparedScene constructor and of prepare_and_score, in the binding's order
#define MOJITO_SCENE_PARAMS                                                                                        \
  int version, bool original, std::int64_t t0_us, const Arr<double>&ego, const Arr<double>&pdm_states,              \
      const Arr<std::int64_t>&pdm_times, const Arr<std::int8_t>&track_type, const Arr<bool>&track_is_agent,         \
      const Arr<double>&track_velocity, int num_steps, const Arr<std::int32_t>&box_step,                           \
      const Arr<std::int32_t>&box_track, const Arr<double>&box_corners, const Arr<double>&map_xy,                  \
      const Arr<std::int64_t>&map_rings, const Arr<std::int64_t>&map_polys, const Arr<std::int8_t>&map_layer,      \
      const std::vector<std::string>&map_ids, const std::vector<std::string>&route_lane_ids,                       \
      const Arr<double>&centerline, const Arr<double>&red_xy, const Arr<std::int64_t>&red_rings,                   \
      const Arr<std::int64_t>&red_polys, const Arr<std::int32_t>&red_light_step, const Arr<double>&human_poses,    \
      double human_interval, const Arr<double>&past_states, const Arr<std::int64_t>&past_times
#define MOJITO_SCENE_ARGS                                                                                           \
  version, original, t0_us, ego, pdm_states, pdm_times, track_type, track_is_agent, track_velocity, num_steps,     \
      box_step, box_track, box_corners, map_xy, map_rings, map_polys, map_layer, map_ids, route_lane_ids,          \
      centerline, red_xy, red_rings, red_polys, red_light_step, human_poses, human_interval, past_states, past_times

sc::PreparedScene::IndexRegion index_region(int index_cells, bool map_index) {
  if (index_cells < 1 || index_cells > 1024) throw py::value_error("index_cells must be in [1, 1024]");
  return map_index ? sc::PreparedScene::IndexRegion::kMap : sc::PreparedScene::IndexRegion::kNone;
}

std::shared_ptr<sc::PreparedScene> make_prepared(MOJITO_SCENE_PARAMS, int index_cells, bool map_index) {
  sc::Scene s = make_scene(MOJITO_SCENE_ARGS);
  const auto region = index_region(index_cells, map_index);
  const sc::Version v = s.version;
  py::gil_scoped_release release;
  return std::make_shared<sc::PreparedScene>(std::move(s), v, index_cells, region);
}

std::vector<std::array<double, 3>> checked_poses(const Arr<double>& poses);

/// A PreparedScene and the result dict of its first proposal (one map pass for the reference and the proposal).
py::tuple prepare_and_score(MOJITO_SCENE_PARAMS, int index_cells, bool map_index, const Arr<double>& poses,
                            double dt, bool full) {
  sc::Scene s = make_scene(MOJITO_SCENE_ARGS);
  const auto region = index_region(index_cells, map_index);
  if (!(dt > 0.0)) throw py::value_error("interval must be positive");
  const auto p = checked_poses(poses);
  const sc::Version v = s.version;
  std::shared_ptr<sc::PreparedScene> prepared;
  sc::Result r;
  {
    py::gil_scoped_release release;
    prepared = std::make_shared<sc::PreparedScene>(std::move(s), v, index_cells, region, p, dt, r);
  }
  return py::make_tuple(std::move(prepared), result_dict(r, full));
}

#undef MOJITO_SCENE_ARGS
#undef MOJITO_SCENE_PARAMS

std::vector<std::array<double, 3>> checked_poses(const Arr<double>& poses) {
  checked(poses, {-1, 3}, "trajectory");
  if (poses.shape(0) < 1) throw py::value_error("trajectory needs at least one pose");
  return poses_of(poses.data(), poses.shape(0));
}

}  // namespace

namespace mojito::bind {

void scoring(py::module_& m) {
  py::class_<sc::PreparedScene, std::shared_ptr<sc::PreparedScene>>(
      m, "PreparedScene", "A scene ready for scoring (PDM-Closed and human simulated once); immutable, thread-safe")
      .def(py::init(&make_prepared), py::arg("version"), py::arg("original"), py::arg("t0_us"), py::arg("ego_state"),
           py::arg("pdm_states"), py::arg("pdm_times_us"), py::arg("track_type"), py::arg("track_is_agent"),
           py::arg("track_velocity"), py::arg("num_steps"), py::arg("box_step"), py::arg("box_track"),
           py::arg("box_corners"), py::arg("map_xy"), py::arg("map_ring_start"), py::arg("map_poly_ring_start"),
           py::arg("map_layer"), py::arg("map_ids"), py::arg("route_lane_ids"), py::arg("centerline"),
           py::arg("red_xy"), py::arg("red_ring_start"), py::arg("red_poly_ring_start"), py::arg("red_light_step"),
           py::arg("human_poses"), py::arg("human_interval"), py::arg("past_states"), py::arg("past_times_us"),
           py::arg("index_cells") = 64, py::arg("map_index") = true)
      .def(
          "score",
          [](const sc::PreparedScene& self, const Arr<double>& poses, double dt, bool full) {
            if (!(dt > 0.0)) throw py::value_error("interval must be positive");
            const auto p = checked_poses(poses);
            sc::Result r;
            {
              py::gil_scoped_release release;
              r = self.score(p, dt);
            }
            return result_dict(r, full);
          },
          py::arg("poses"), py::arg("interval"), py::arg("full") = true,
          "Scores one (T, 3) trajectory; returns a dict of sub-metrics (full = false: the official columns only)")
      .def(
          "score_many",
          [](const sc::PreparedScene& self, const Arr<double>& poses, double dt, int num_threads) {
            checked(poses, {-1, -1, 3}, "trajectories");
            if (poses.shape(1) < 1) throw py::value_error("trajectories need at least one pose");
            if (!(dt > 0.0)) throw py::value_error("interval must be positive");
            const py::ssize_t k = poses.shape(0), t = poses.shape(1);
            std::vector<std::vector<std::array<double, 3>>> all(static_cast<std::size_t>(k));
            for (py::ssize_t i = 0; i < k; ++i) all[i] = poses_of(poses.data() + i * t * 3, t);
            constexpr std::size_t nc = std::size(kColumns);
            Arr<double> table({k, static_cast<py::ssize_t>(nc)});
            double* out = table.mutable_data();
            {
              py::gil_scoped_release release;
              mojito::parallel_for(static_cast<std::size_t>(k), num_threads,
                                   [&](std::size_t i) { fill_row(self.score(all[i], dt), out + i * nc); });
            }
            py::dict d;
            for (std::size_t c = 0; c < nc; ++c) d[kColumns[c]] = table[py::make_tuple(py::slice(0, k, 1), c)];
            return d;
          },
          py::arg("poses"), py::arg("interval"), py::arg("num_threads") = 0,
          "Scores K trajectories (K, T, 3) in parallel; returns a dict of (K,) arrays")
      .def_property_readonly("pdm_simulated_states", [](const sc::PreparedScene& s) { return states_array(s.pdm_simulated()); })
      .def_property_readonly("human_simulated_states", [](const sc::PreparedScene& s) { return states_array(s.human_simulated()); })
      .def_property_readonly(
          "pdm_metrics", [](const sc::PreparedScene& s) { return metrics_dict(s.pdm_metrics()); },
          "PDM-Closed's NC, DAC, DDC, TLC and raw progress (the metrics of its EP normalisation)");

  m.def("prepare_and_score", &prepare_and_score,
        "PreparedScene(...scene arguments, index_cells, map_index) and its score(poses, interval, full), as "
        "(prepared, result dict); the reference and the first proposal share one pass over the map");

  m.def(
      "score_scenes",
      [](const std::vector<std::shared_ptr<sc::PreparedScene>>& scenes, const std::vector<Arr<double>>& poses,
         double dt, int num_threads) {
        if (scenes.size() != poses.size()) throw py::value_error("one trajectory per scene is required");
        if (!(dt > 0.0)) throw py::value_error("interval must be positive");
        std::vector<std::vector<std::array<double, 3>>> all(poses.size());
        for (std::size_t i = 0; i < poses.size(); ++i) {
          if (!scenes[i]) throw py::value_error("scene is None");
          all[i] = checked_poses(poses[i]);
        }
        std::vector<sc::Result> results(scenes.size());
        {
          py::gil_scoped_release release;
          mojito::parallel_for(scenes.size(), num_threads, [&](std::size_t i) { results[i] = scenes[i]->score(all[i], dt); });
        }
        py::list out;
        for (const auto& r : results) out.append(result_dict(r));
        return out;
      },
      py::arg("scenes"), py::arg("trajectories"), py::arg("interval"), py::arg("num_threads") = 0,
      "Scores one trajectory per prepared scene, in parallel");

  m.def(
      "extended_comfort",
      [](const Arr<double>& now, const Arr<double>& prev, double dt_s) {
        const auto a = states_of(now, "now"), b = states_of(prev, "previous");
        return sc::extended_comfort(a, b, dt_s);
      },
      py::arg("now"), py::arg("previous"), py::arg("dt_s"),
      "Two-frame extended comfort (1 or 0) of simulated states of frames dt_s apart");

  m.def(
      "comfort_checks",
      [](const Arr<double>& states, int version) {
        if (version != 1 && version != 2) throw py::value_error("version must be 1 or 2");
        const auto s = states_of(states, "states");
        if (s.size() < 8) throw py::value_error("comfort needs at least 8 states");
        return sc::comfort_checks(s, version == 1 ? sc::Version::V1 : sc::Version::V2);
      },
      py::arg("states"), py::arg("version"),
      "The six comfort checks [lon acc, lat acc, jerk, lon jerk, yaw acc, yaw rate] of states at 0.1 s");

  m.def(
      "savgol_filter",
      [](const Arr<double>& x, int window, int polyorder, int deriv, double delta) {
        checked(x, {-1}, "x");
        const int n = static_cast<int>(x.size());
        if (window > n) throw py::value_error("window longer than the series");
        if (polyorder >= window) throw py::value_error("polyorder must be less than window");
        sc::SavgolFilter f(window, polyorder, deriv, delta);
        Arr<double> y(n);
        f.apply(x.data(), y.mutable_data(), n);
        return y;
      },
      py::arg("x"), py::arg("window_length"), py::arg("polyorder"), py::arg("deriv") = 0, py::arg("delta") = 1.0,
      "Savitzky-Golay filter with scipy.signal.savgol_filter(mode='interp') semantics");

  m.def(
      "simulate",
      [](const Arr<double>& reference, const Arr<double>& initial) {
        const auto ref = states_of(reference, "reference");
        checked(initial, {sc::STATE_SIZE}, "initial");
        sc::State s0;
        for (int j = 0; j < sc::STATE_SIZE; ++j) s0[j] = initial.data()[j];
        sc::Trajectory out;
        {
          py::gil_scoped_release release;
          out = sc::simulate(ref, s0);
        }
        return states_array(out);
      },
      py::arg("reference"), py::arg("initial"), "LQR tracker + kinematic bicycle over a 10 Hz reference");

  m.def(
      "polygons_intersect",
      [](const Arr<double>& a, const Arr<double>& b_xy, const Arr<std::int64_t>& b_rings) {
        const auto pa = points_of(a, "a");
        const auto pb = points_of(b_xy, "b");
        if (pa.size() < 3 || pb.size() < 3) throw py::value_error("polygons need >= 3 vertices");
        std::vector<std::int64_t> rings = vec_of(b_rings);
        sc::PolygonSet set;
        set.xy = pb;
        set.ring_start = rings;
        set.poly_ring_start = {0, static_cast<std::int64_t>(rings.size() - 1)};
        sc::AABB box;
        for (const auto& p : pa) box.expand(p);
        return sc::intersects(pa.data(), pa.size(), box, set.view(0));
      },
      py::arg("a"), py::arg("b_xy"), py::arg("b_ring_start"),
      "Whether simple polygon a and polygon b (rings in b_xy split at b_ring_start) share a point");

  m.def(
      "points_in_polygon",
      [](const Arr<double>& pts, const Arr<double>& xy, const Arr<std::int64_t>& rings) {
        const auto p = points_of(pts, "points");
        sc::PolygonSet set;
        set.xy = points_of(xy, "polygon");
        set.ring_start = vec_of(rings);
        set.poly_ring_start = {0, static_cast<std::int64_t>(set.ring_start.size() - 1)};
        const sc::PolygonView v = set.view(0);
        Arr<int> out(static_cast<py::ssize_t>(p.size()));
        for (std::size_t i = 0; i < p.size(); ++i) out.mutable_data()[i] = v.locate(p[i]);
        return out;
      },
      py::arg("points"), py::arg("xy"), py::arg("ring_start"),
      "Location of each point: 1 interior, 0 boundary, -1 exterior");

  m.def(
      "polyline_project",
      [](const Arr<double>& line, const Arr<double>& pts) {
        const sc::Polyline pl(points_of(line, "line"));
        const auto p = points_of(pts, "points");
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
