#include "scoring/validation.hpp"

#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>
#include <string>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace mojito::scoring {
namespace {

// The Python ScoringScene's names of the fields: the ones users see in the messages.
constexpr const char* kStateFields[STATE_SIZE] = {"x",  "y",  "heading",        "vx",       "vy",
                                                  "ax", "ay", "steering_angle", "steering_rate",
                                                  "yaw_rate", "yaw_acceleration"};
constexpr const char* kStateUnits[STATE_SIZE] = {"m", "m", "rad", "m/s", "m/s", "m/s²", "m/s²", "rad", "rad/s",
                                                 "rad/s", "rad/s²"};
constexpr double kStateBound[STATE_SIZE] = {
    limits::kMaxAbsCoordinate, limits::kMaxAbsCoordinate, limits::kMaxAbsHeading,  limits::kMaxAbsDynamics,
    limits::kMaxAbsDynamics,   limits::kMaxAbsDynamics,   limits::kMaxAbsDynamics, limits::kMaxAbsDynamics,
    limits::kMaxAbsDynamics,   limits::kMaxAbsDynamics,   limits::kMaxAbsDynamics};

[[noreturn]] void fail(const std::string& what) { throw std::invalid_argument(what); }

std::string num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

/// "name[i] field = value": NaN / infinity named as such, finite values against their bound.
[[noreturn]] void fail_value(const std::string& where, double v, double bound, const char* unit) {
  if (!std::isfinite(v)) fail(where + " holds NaN or infinite values");
  fail(where + " = " + num(v) + " is outside ±" + num(bound) + " " + unit);
}

/// Whether |v[i]| <= bound for every i (false for NaN): one branch-free pass, the common case (with SSE2,
/// four values per step: cmpnle is true for |v| > bound and for NaN, as !(|v| <= bound)).
bool all_within(const double* v, std::size_t n, double bound) {
  std::size_t i = 0;
  bool ok = true;
#if defined(__SSE2__)
  const __m128d sign = _mm_set1_pd(-0.0), lim = _mm_set1_pd(bound);
  __m128d bad0 = _mm_setzero_pd(), bad1 = _mm_setzero_pd();
  for (; i + 4 <= n; i += 4) {
    bad0 = _mm_or_pd(bad0, _mm_cmpnle_pd(_mm_andnot_pd(sign, _mm_loadu_pd(v + i)), lim));
    bad1 = _mm_or_pd(bad1, _mm_cmpnle_pd(_mm_andnot_pd(sign, _mm_loadu_pd(v + i + 2)), lim));
  }
  ok = _mm_movemask_pd(_mm_or_pd(bad0, bad1)) == 0;
#endif
  for (; i < n; ++i) ok &= std::fabs(v[i]) <= bound;
  return ok;
}

/// Every field of every state within its bound; the message names the state by index, or only `name` for a
/// single state (indexed = false).
void check_states(const std::vector<State>& states, const char* name, bool indexed = true) {
  bool ok = true;
  for (const State& s : states)
    ok &= all_within(s.data(), 2, limits::kMaxAbsCoordinate) & all_within(s.data() + 2, 1, limits::kMaxAbsHeading) &
          all_within(s.data() + 3, STATE_SIZE - 3, limits::kMaxAbsDynamics);
  if (ok) return;
  for (std::size_t i = 0; i < states.size(); ++i)
    for (int j = 0; j < STATE_SIZE; ++j)
      if (!(std::fabs(states[i][j]) <= kStateBound[j]))
        fail_value(std::string(name) + (indexed ? "[" + std::to_string(i) + "] " : " ") + kStateFields[j], states[i][j],
                   kStateBound[j], kStateUnits[j]);
}

bool time_out_of_range(std::int64_t t) { return t < -limits::kMaxAbsTimeUs || t > limits::kMaxAbsTimeUs; }

[[noreturn]] void fail_time(std::int64_t t, const std::string& where) {
  fail(where + " = " + std::to_string(t) + " µs is outside ±2^53 µs");
}

void check_increasing_times(const std::vector<std::int64_t>& t, const char* name) {
  for (std::size_t i = 0; i < t.size(); ++i) {
    if (time_out_of_range(t[i])) fail_time(t[i], std::string(name) + "[" + std::to_string(i) + "]");
    if (i > 0 && t[i] <= t[i - 1])
      fail(std::string(name) + " must increase strictly: [" + std::to_string(i - 1) + "] = " + std::to_string(t[i - 1]) +
           ", [" + std::to_string(i) + "] = " + std::to_string(t[i]));
  }
}

/// CSR offsets over the observation steps: num_steps + 1 of them, from 0, non-decreasing, up to `items`.
void check_step_offsets(const std::vector<std::int64_t>& start, int num_steps, std::size_t items, const char* name) {
  if (start.size() != static_cast<std::size_t>(num_steps) + 1)
    fail(std::string(name) + ": " + std::to_string(start.size()) + " step offsets for " + std::to_string(num_steps) +
         " steps (need num_steps + 1)");
  if (start.front() != 0 || start.back() != static_cast<std::int64_t>(items))
    fail(std::string(name) + ": step offsets must run from 0 to " + std::to_string(items));
  for (std::size_t k = 1; k < start.size(); ++k)
    if (start[k] < start[k - 1]) fail(std::string(name) + ": step offsets must not decrease");
}

void check_size(std::size_t got, std::size_t want, const char* name, const char* per) {
  if (got != want)
    fail(std::string(name) + " needs one entry per " + per + " (" + std::to_string(want) + "), got " + std::to_string(got));
}

/// Points as 2n doubles (x, y, x, y, ...) within `bound`; the message names point i / per of `name`.
void check_xy(const Vec2* points, std::size_t n, double bound, const char* name, std::size_t per, const char* unit) {
  if (n == 0 || all_within(&points[0].x, 2 * n, bound)) return;
  for (std::size_t i = 0; i < n; ++i)
    for (int c = 0; c < 2; ++c) {
      const double v = c == 0 ? points[i].x : points[i].y;
      if (std::fabs(v) <= bound) continue;
      std::string where = std::string(name) + "[" + std::to_string(i / per) + "]";
      if (per > 1) where += "[" + std::to_string(i % per) + "]";
      fail_value(where + (c == 0 ? " x" : " y"), v, bound, unit);
    }
}

}  // namespace

void validate_points(const Vec2* points, std::size_t n, const char* name) {
  check_xy(points, n, limits::kMaxAbsCoordinate, name, 1, "m");
}

void validate_polygons(const PolygonSet& set, const char* name) {
  const auto& rs = set.ring_start;
  const auto& ps = set.poly_ring_start;
  const std::string n(name);
  if (rs.empty() || rs.front() != 0 || rs.back() != static_cast<std::int64_t>(set.xy.size()))
    fail(n + ": ring offsets must run from 0 to the vertex count (" + std::to_string(set.xy.size()) + ")");
  for (std::size_t i = 0; i + 1 < rs.size(); ++i)
    if (rs[i + 1] - rs[i] < 3) fail(n + ": ring " + std::to_string(i) + " has fewer than 3 vertices");
  if (ps.empty() || ps.front() != 0 || ps.back() != static_cast<std::int64_t>(rs.size() - 1))
    fail(n + ": polygon offsets must run from 0 to the ring count (" + std::to_string(rs.size() - 1) + ")");
  for (std::size_t i = 0; i + 1 < ps.size(); ++i)
    if (ps[i + 1] <= ps[i]) fail(n + ": polygon " + std::to_string(i) + " has no ring");
  validate_points(set.xy.data(), set.xy.size(), (n + ".xy").c_str());
}

void validate_poses(const PosesRef& poses, const char* name) {
  const std::ptrdiff_t t = poses.rows();
  if (t < 1 || t > limits::kMaxPoses)
    fail(std::string(name) + " needs 1 to " + std::to_string(limits::kMaxPoses) + " poses, got " + std::to_string(t));
  bool ok = true;
  for (std::ptrdiff_t i = 0; i < t; ++i) {
    ok &= std::fabs(poses(i, 0)) <= limits::kMaxAbsCoordinate;
    ok &= std::fabs(poses(i, 1)) <= limits::kMaxAbsCoordinate;
    ok &= std::fabs(poses(i, 2)) <= limits::kMaxAbsHeading;
  }
  if (ok) return;
  for (std::ptrdiff_t i = 0; i < t; ++i)
    for (int j = 0; j < 3; ++j) {
      const double bound = j < 2 ? limits::kMaxAbsCoordinate : limits::kMaxAbsHeading;
      if (!(std::fabs(poses(i, j)) <= bound))
        fail_value(std::string(name) + "[" + std::to_string(i) + "] " + kStateFields[j], poses(i, j), bound,
                   kStateUnits[j]);
    }
}

void validate_states(const std::vector<State>& states, const char* name) { check_states(states, name); }

void validate_simulated(const Trajectory& states, const char* name) {
  const bool finite = states.empty() || all_within(states.data()->data(), STATE_SIZE * states.size(),
                                                   std::numeric_limits<double>::max());
  if (!finite)
    fail(std::string(name) + ": the simulated ego states are not finite (the tracker cannot follow these poses)");
}

void validate_interval(double seconds, const char* name) {
  if (!(seconds >= limits::kMinInterval && seconds <= limits::kMaxInterval))
    fail(std::string(name) + " must be within [" + num(limits::kMinInterval) + ", " + num(limits::kMaxInterval) +
         "] s between poses, got " + num(seconds));
}

void validate_index_cells(int cells) {
  if (cells < 1 || cells > limits::kMaxIndexCells)
    fail("index_cells must be in [1, " + std::to_string(limits::kMaxIndexCells) + "], got " + std::to_string(cells));
}

void validate_scene(const Scene& sc, Version version) {
  if (time_out_of_range(sc.t0_us)) fail_time(sc.t0_us, "timepoint_us");
  check_states({sc.ego}, "ego_state", false);
  // PDM-Closed reference
  if (sc.pdm_states.size() < 2 || sc.pdm_times_us.size() != sc.pdm_states.size())
    fail("pdm_states needs >= 2 states and one pdm_times_us entry per state, got " +
         std::to_string(sc.pdm_states.size()) + " states and " + std::to_string(sc.pdm_times_us.size()) + " times");
  check_states(sc.pdm_states, "pdm_states");
  check_increasing_times(sc.pdm_times_us, "pdm_times_us");
  // observation steps
  if (sc.num_steps < kNumSteps || sc.num_steps > limits::kMaxSteps)
    fail("num_steps must be in [" + std::to_string(kNumSteps) + ", " + std::to_string(limits::kMaxSteps) + "], got " +
         std::to_string(sc.num_steps));
  if (version == Version::V1 && sc.num_steps < 50)
    fail("v1 scoring needs 50+ observation steps (TTC looks 0.9 s past 4 s); scene has " + std::to_string(sc.num_steps));
  // tracks and boxes
  const std::size_t na = sc.track_type.size(), nb = sc.box_corners.size();
  check_size(sc.track_is_agent.size(), na, "track_is_agent", "track");
  check_size(sc.track_velocity.size(), na, "track_velocity", "track");
  check_xy(sc.track_velocity.data(), na, limits::kMaxAbsDynamics, "track_velocity", 1, "m/s");
  check_size(sc.box_track.size(), nb, "box_track", "box");
  check_step_offsets(sc.step_box_start, sc.num_steps, nb, "box_step");
  std::size_t outside = 0;  // one unsigned compare per box (negative indices wrap to huge values)
  for (std::size_t i = 0; i < nb; ++i) outside += static_cast<std::uint64_t>(static_cast<std::int64_t>(sc.box_track[i])) >= na;
  for (std::size_t i = 0; i < nb && outside; ++i)
    if (sc.box_track[i] < 0 || static_cast<std::size_t>(sc.box_track[i]) >= na)
      fail("box_track[" + std::to_string(i) + "] = " + std::to_string(sc.box_track[i]) + " indexes outside the " +
           std::to_string(na) + " tracks");
  if (nb > 0) check_xy(sc.box_corners.data()->data(), 4 * nb, limits::kMaxAbsCoordinate, "box_corners", 4, "m");
  // map
  validate_polygons(sc.map, "map_polygons");
  check_size(sc.map_layer.size(), sc.map.size(), "map_layers", "map polygon");
  check_size(sc.map_on_route.size(), sc.map.size(), "map route flags", "map polygon");
  if (sc.centerline.size() < 2) fail("centerline needs >= 2 points, got " + std::to_string(sc.centerline.size()));
  validate_points(sc.centerline.data(), sc.centerline.size(), "centerline");
  // red lights
  validate_polygons(sc.red_lights, "red_light_polygons");
  check_step_offsets(sc.step_red_start, sc.num_steps, sc.red_lights.size(), "red_light_step");
  // human (v2)
  if (sc.human_poses.rows() > 0) validate_poses(sc.human_poses, "human_trajectory");
  validate_interval(sc.human_interval, "human_interval");
  if (sc.past_times_us.size() != sc.past_states.size())
    fail("past_states and past_times_us differ in length (" + std::to_string(sc.past_states.size()) + " vs " +
         std::to_string(sc.past_times_us.size()) + ")");
  check_states(sc.past_states, "past_states");
  check_increasing_times(sc.past_times_us, "past_times_us");
  if (!sc.past_times_us.empty() && sc.past_times_us.back() - sc.past_times_us.front() > limits::kMaxHistorySpanUs)
    fail("past_times_us spans " + std::to_string(sc.past_times_us.back() - sc.past_times_us.front()) +
         " µs, more than the " + std::to_string(limits::kMaxHistorySpanUs) + " µs of history the scorer accepts");
}

}  // namespace mojito::scoring
