// Checks of everything the scorer reads from outside: a Scene, trajectory poses, intervals and index options.
//
// Every public entry point runs these before any arithmetic (PreparedScene's constructors and score(), the
// batch functions, the Python binding through them), so C++ and Python callers get the same checks. A
// violation throws std::invalid_argument (ValueError in Python) naming the field, what was expected and
// what came.
//
// The bounds keep every later loop and allocation proportional to the input and every product far from
// overflow: a scene inside them scores finite values (or fails with a named reason), whatever its content.
// Each bound is far beyond what a real NAVSIM scene holds (the numbers in parentheses).
#pragma once

#include <cstddef>
#include <cstdint>

#include "scoring/scene.hpp"

namespace mojito::scoring {

namespace limits {
/// |x|, |y| of every position (m; global or ego frame): 10,000 km (nuPlan's UTM coordinates stay below
/// 6e6 m), so sums and cross products of coordinates stay exact enough and finite.
constexpr double kMaxAbsCoordinate = 1e7;
/// |heading| (rad): unwrapped headings may leave [-π, π) by a few turns (caches hold principal values).
constexpr double kMaxAbsHeading = 1e3;
/// |value| of every other state field (m/s, m/s², rad, rad/s, rad/s²) and of track velocities: 1,000 m/s
/// is three times the speed of sound (road users stay below 70 m/s).
constexpr double kMaxAbsDynamics = 1e3;
/// |time| (µs) of every time stamp: 2^53, so that times convert to double exactly (about 285 years
/// around the epoch; logs hold Unix times near 1.6e15 µs).
constexpr std::int64_t kMaxAbsTimeUs = std::int64_t{1} << 53;
/// Span of the past ego states (µs): 20 s (NAVSIM keeps 1.5 s). HC interpolates them every 0.1 s.
constexpr std::int64_t kMaxHistorySpanUs = 20'000'000;
/// Observation steps of a scene (NAVSIM: 41 in v2, 51 in v1); the scorer reads the first 50.
constexpr int kMaxSteps = 10'000;
/// Seconds between trajectory poses (NAVSIM: 0.5 or 0.1 s): at least 1 ms, so that consecutive poses get
/// distinct integer-µs time stamps, and at most a minute.
constexpr double kMinInterval = 1e-3, kMaxInterval = 60.0;
/// Poses of one trajectory (NAVSIM: 8 or 40).
constexpr std::ptrdiff_t kMaxPoses = 100'000;
/// Cells along the longer side of the map grid.
constexpr int kMaxIndexCells = 1024;
}  // namespace limits

/// The whole scene, for scoring with `version`: sizes and offsets consistent, times strictly increasing
/// and bounded, every value finite and within the limits above. v1 needs 50+ observation steps (its TTC
/// looks 0.9 s past the 4 s horizon, docs/navsim_scoring.md §5.4).
void validate_scene(const Scene& scene, Version version);

/// One trajectory: 1 .. kMaxPoses poses, |x|, |y| <= kMaxAbsCoordinate, |heading| <= kMaxAbsHeading.
void validate_poses(const PosesRef& poses, const char* name);

/// Seconds between poses: finite, within [kMinInterval, kMaxInterval].
void validate_interval(double seconds, const char* name);

/// Cells along the longer side of the map grid: within [1, kMaxIndexCells].
void validate_index_cells(int cells);

/// The offsets of a PolygonSet: ring offsets from 0 to the vertex count with >= 3 vertices per ring,
/// polygon offsets from 0 to the ring count with >= 1 ring per polygon, coordinates bounded.
void validate_polygons(const PolygonSet& set, const char* name);

/// States (n x 11): every field finite and within its bound (x, y: kMaxAbsCoordinate; heading:
/// kMaxAbsHeading; the rest: kMaxAbsDynamics).
void validate_states(const std::vector<State>& states, const char* name);

/// Simulated states, every value finite: the tracker's fits could lose a pivot to rounding on poses inside
/// the bounds but far from any driving, and NaN must never reach the geometry (its sorts and grid cells).
void validate_simulated(const Trajectory& states, const char* name);

/// n points (x, y), each coordinate within kMaxAbsCoordinate.
void validate_points(const Vec2* points, std::size_t n, const char* name);

}  // namespace mojito::scoring
