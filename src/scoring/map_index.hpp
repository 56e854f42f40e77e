// Point-in-polygon queries on the drivable-map polygons (shapely `contains` semantics: a point on a
// boundary is outside), through one classified uniform grid.
#pragma once

#include <cstdint>
#include <vector>

#include "scoring/geometry.hpp"

namespace mojito::scoring {

struct PolygonSet;

/// A uniform grid over the polygons' boxes. For every polygon, the cells that its boundary may touch (edge
/// boxes, padded) keep that polygon's edges in the cell; every other cell of its box is wholly inside or
/// wholly outside (a closed cell that no edge touches holds no boundary point), and only "inside" cells
/// are listed. A point in an inside cell is answered without an edge test; a point in a boundary cell
/// casts GEOS's ray towards +x over the edges of the cells to its right, up to the first cell without an
/// edge of that polygon, whose known state completes the crossing count (same answers as
/// PolygonView::locate, exactly: every edge near the point is tested as GEOS does).
///
/// Building is one pass over the edges and one right-to-left sweep over the cells of each polygon's box
/// (the state of a cell is the parity of the crossings to its right, as in a scanline fill): no point test.
class MapIndex {
 public:
  MapIndex() = default;
  /// cells: cells along the longer side of the box of all polygons (cell side at least 0.25 m).
  MapIndex(const PolygonSet& polygons, int cells);

  /// out = the polygons strictly containing p, in increasing order.
  void hits(const Vec2& p, std::vector<int>& out) const;
  /// Whether polygon `poly` strictly contains p.
  bool contains(int poly, const Vec2& p) const;

 private:
  struct Edge {
    Vec2 a, b;
    int ring;  // ring within its polygon (0: exterior)
    int col0;  // first grid column of its padded box
  };
  struct Item {
    std::int32_t poly;
    bool inside;                   // wholly inside (no edge) or boundary (edges edge_begin .. edge_end)
    std::uint32_t edge_begin = 0;  // into cell_edges_
    std::uint32_t edge_end = 0;
  };

  /// 1 interior, 0 boundary, -1 exterior of polygon `poly` for p in grid cell (cx, cy) listed as boundary.
  int locate_boundary(int poly, const Vec2& p, int cx, int cy) const;
  const Item* find(std::size_t cell, int poly) const;
  bool cell_of(const Vec2& p, int& cx, int& cy) const;

  std::vector<PolygonView> views_;
  std::vector<int> last_col_;  // last grid column of each polygon's padded box
  double x0_ = 0, y0_ = 0, cell_ = 1;
  int nx_ = 0, ny_ = 0;
  std::vector<Edge> edges_;
  std::vector<std::uint32_t> cell_edges_;   // edge ids of the boundary items
  std::vector<std::uint32_t> cell_start_;   // (nx·ny + 1) offsets into items_
  std::vector<Item> items_;                 // per cell, by increasing polygon id
};

}  // namespace mojito::scoring
