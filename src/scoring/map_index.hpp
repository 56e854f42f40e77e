// The map side of the ego-area flags (docs/navsim_scoring.md §5.1): which drivable-map polygons strictly contain
// each ego corner and centre (shapely `contains`: a point on a boundary is outside), and from that, per
// state, whether the ego spans several lanes, leaves the drivable area, drives off route, or has its centre
// in an intersection.
//
// Two ways to answer, with the same answers:
// - kMap: a classified uniform grid over the whole map (and banded polygon edges), built once; for many
//   proposals (map_index.cpp);
// - kNone: no index; each evaluation walks the edges of every polygon once for all its query points
//   (map_walk.cpp); far cheaper to set up, for one or a few proposals.
// The grid is an accelerator only: when a map would need more than kMaxGridEntriesPerCell entries per
// cell (huge overlapping polygons, a hostile shape), the index falls back to the walk.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "scoring/ego.hpp"
#include "scoring/indexed_polygon.hpp"
#include "scoring/scene.hpp"

namespace mojito::scoring {

/// The ego-area flags of a run of states (pointers into EgoAreas; 1 = the condition holds).
struct AreaFlags {
  const std::uint8_t *multiple, *nondrivable, *oncoming, *centre_in_inter;
};

/// The ego-area flags of every state of one or more trajectories, back to back.
struct EgoAreas {
  std::vector<std::uint8_t> multiple;         // corners in > 1 lane, and no lane holds all four
  std::vector<std::uint8_t> nondrivable;      // some corner in no drivable polygon
  std::vector<std::uint8_t> oncoming;         // centre in no on-route lane / lane connector
  std::vector<std::uint8_t> centre_in_inter;  // centre in an intersection (v2 only; 0 in v1)
  void reset(std::size_t n) {
    multiple.assign(n, 0), nondrivable.assign(n, 0), oncoming.assign(n, 0), centre_in_inter.assign(n, 0);
  }
  /// The flags of the states from `first` on.
  AreaFlags part(std::size_t first) const {
    return {multiple.data() + first, nondrivable.data() + first, oncoming.data() + first, centre_in_inter.data() + first};
  }
};

class MapIndex {
 public:
  enum class Region {
    kMap,   // a classified grid over the whole map, built once: for many proposals
    kNone,  // no index: one walk over the polygons' edges per evaluation, for one or a few proposals
  };
  static constexpr std::size_t kMaxGridEntriesPerCell = 64;  // real maps need a few

  MapIndex() = default;
  /// Indexes the map of a validated scene, which must outlive the index (it keeps views into it).
  /// cells: grid cells along the map's longer side (kMap only; validate_index_cells' range).
  MapIndex(const Scene& scene, Version version, Region region, int cells);

  /// The flags of every state whose corners and centre are `coords` (out resized to coords.size()).
  void areas(const std::vector<EgoCoords>& coords, EgoAreas& out) const;

  /// Whether p lies strictly inside an INTERSECTION polygon.
  bool in_intersection(const Vec2& p) const;

  /// Whether point queries go through the grid (kMap within its budget) or the walk.
  bool has_grid() const { return grid_nx_ > 0; }

 private:
  void build_grid(const std::vector<PolygonView>& views, const AABB& all, int cells);
  void point_hits(const Vec2& p, std::vector<int>& hits) const;
  void areas_by_grid(const std::vector<EgoCoords>& coords, EgoAreas& out) const;
  void areas_by_polygon(const std::vector<EgoCoords>& coords, EgoAreas& out) const;

  const Scene* scene_ = nullptr;
  Version version_ = Version::V1;
  std::vector<IndexedPolygon> polys_;  // kMap: banded where the grid needs it; kNone: unbanded (views only)
  std::vector<int> intersection_polys_;
  // uniform grid over the map polygons' boxes (grid_nx_ = 0: none)
  double grid_x0_ = 0, grid_y0_ = 0, grid_cell_ = 1;
  int grid_nx_ = 0, grid_ny_ = 0;
  std::vector<std::int64_t> grid_start_;
  std::vector<std::int32_t> grid_items_;  // polygon id (boundary cell) or ~id (cell wholly inside)
};

}  // namespace mojito::scoring
