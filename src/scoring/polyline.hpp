// The route centerline as a polyline, with shapely / GEOS semantics (docs/navsim_scoring.md §4, G8-G9):
// `project` is LineString.project (GEOS LengthIndexOfPoint: the FIRST segment at the least distance wins a
// tie), `distance` is LineString.distance (GEOS Distance::pointToSegment), zero-length segments (duplicated
// vertices at lane joins) included.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "scoring/geometry.hpp"

namespace mojito::scoring {

/// A polyline with cumulative lengths, for projection and distance. Immutable once built: const methods
/// may run concurrently.
class Polyline {
 public:
  /// Segment-grid entries allowed per segment (plus a constant): beyond that (long segments across the
  /// whole grid, a hostile shape) distance() visits every segment instead; the same minimum.
  static constexpr std::size_t kMaxGridEntriesPerSegment = 64;

  Polyline() = default;
  /// with_grid = false: no segment grid (cheaper to build; distance() then visits every segment, the same
  /// minimum): for users that only project().
  explicit Polyline(std::vector<Vec2> pts, bool with_grid = true);

  /// Arc length of the nearest point (GEOS LengthIndexOfPoint::indexOfFromStart: the first segment at the
  /// least distance). Chunks of kChunk segments whose box is clearly farther than some vertex (or than the
  /// nearest segment so far) are skipped: their segments' distances exceed the least one, so the first
  /// segment attaining it, and the result, are those of the scan over every segment.
  double project(const Vec2& p) const;

  /// Euclidean distance from p to the polyline (exact minimum over all segments; a uniform grid of the
  /// segments' boxes is searched in rings around p until no farther cell can hold a closer segment).
  double distance(const Vec2& p) const;

  /// The same minimum by visiting every segment (reference and fallback outside the grid).
  double distance_all(const Vec2& p) const;

  std::size_t size() const { return pts_.size(); }

 private:
  void build_grid();

  static constexpr std::size_t kChunk = 16;  // segments per chunk box (project)
  std::vector<Vec2> pts_;
  std::vector<double> seg_len_;
  std::vector<double> start_;     // arc length at each segment's start
  std::vector<AABB> chunk_box_;   // box of segments [kChunk c, kChunk (c + 1))
  double gx0_ = 0, gy0_ = 0, cell_ = 1;
  int nx_ = 0, ny_ = 0;  // 0: no grid
  std::vector<std::size_t> cell_start_;
  std::vector<std::uint32_t> cell_items_;
};

}  // namespace mojito::scoring
