#include "scoring/map_index.hpp"

#include <algorithm>
#include <cmath>
#include <utility>

namespace mojito::scoring {

MapIndex::MapIndex(const Scene& scene, Version version, Region region, int cells) : scene_(&scene), version_(version) {
  const Scene& sc = scene;
  const std::size_t np = sc.map.size();
  std::vector<PolygonView> views(np);
  AABB all;
  for (std::size_t p = 0; p < np; ++p) {
    views[p] = sc.map.view(p);
    all.expand({views[p].box.min_x, views[p].box.min_y});
    all.expand({views[p].box.max_x, views[p].box.max_y});
    if (sc.map_layer[p] == layer::INTERSECTION) intersection_polys_.push_back(static_cast<int>(p));
  }
  polys_.resize(np);
  for (std::size_t p = 0; p < np; ++p) polys_[p] = IndexedPolygon::unbanded(views[p]);
  if (region == Region::kMap && np > 0) build_grid(views, all, cells);
}

void MapIndex::build_grid(const std::vector<PolygonView>& views, const AABB& all, int cells) {
  // Classified uniform grid over the whole map (Region::kMap only): for every polygon, the cells its
  // boundary may touch (edge boxes, padded) need the exact test; every other cell of its box is wholly
  // inside or wholly outside (a closed cell that no edge touches cannot contain boundary points), decided
  // once with the exact test at the cell centre. Most point queries then answer without visiting an edge.
  // Points outside the grid take the exact test against every polygon.
  const std::size_t np = views.size();
  const AABB& g = all;
  const double w = std::max(g.max_x - g.min_x, 1e-6), h = std::max(g.max_y - g.min_y, 1e-6);
  grid_cell_ = std::max(w, h) / cells;
  grid_cell_ = std::max(grid_cell_, 0.25);
  grid_nx_ = std::max(1, static_cast<int>(std::ceil(w / grid_cell_)));
  grid_ny_ = std::max(1, static_cast<int>(std::ceil(h / grid_cell_)));
  grid_x0_ = g.min_x;
  grid_y0_ = g.min_y;
  // pad edge boxes far beyond the rounding of the cell-index arithmetic (ulp of the coordinates)
  const double extent = std::max({1.0, std::fabs(all.min_x), std::fabs(all.max_x), std::fabs(all.min_y), std::fabs(all.max_y)});
  const double pad = 1e-9 * extent + 1e-9;
  // the grid's closed extent (its last cells may reach past the region), padded: a polygon or edge whose
  // box misses it touches no cell
  AABB ext;
  ext.expand({grid_x0_ - pad, grid_y0_ - pad});
  ext.expand({grid_x0_ + grid_nx_ * grid_cell_ + pad, grid_y0_ + grid_ny_ * grid_cell_ + pad});
  // clamp(floor(t)) as clamp(truncate(t)): they differ only for t < 0, where both clamp to 0 (and the
  // truncation is no libm call on x86-64 without SSE4.1)
  auto cx_of = [&](double x) { return std::clamp(static_cast<int>((x - grid_x0_) / grid_cell_), 0, grid_nx_ - 1); };
  auto cy_of = [&](double y) { return std::clamp(static_cast<int>((y - grid_y0_) / grid_cell_), 0, grid_ny_ - 1); };
  const std::size_t ncells = static_cast<std::size_t>(grid_nx_) * grid_ny_;
  // the cells visited below (polygon boxes and edge boxes) bound both the time and the entries; past the
  // budget the grid is dropped (the walk gives the same answers), after at most one more box of work
  std::size_t edges = 0;
  for (const PolygonView& v : views)
    for (std::int64_t r = v.first_ring; r < v.end_ring; ++r) edges += v.ring_size(r);
  const std::size_t budget = kMaxGridEntriesPerCell * ncells + 16 * edges;
  std::size_t work = 0;
  // one pass collecting (cell, entry) pairs, then a counting sort into one CSR array
  std::vector<std::pair<std::uint32_t, std::int32_t>> entries;
  std::vector<std::uint8_t> state;  // per cell of the polygon's box: 0 unknown, 1 boundary
  for (std::size_t p = 0; p < np; ++p) {
    const AABB& b = views[p].box;
    if (!(b.max_x >= ext.min_x && b.min_x <= ext.max_x && b.max_y >= ext.min_y && b.min_y <= ext.max_y)) {
      polys_[p] = IndexedPolygon::unbanded(views[p]);  // never in a cell: full scans only
      continue;
    }
    const int x0 = cx_of(b.min_x - pad), x1 = cx_of(b.max_x + pad), y0 = cy_of(b.min_y - pad), y1 = cy_of(b.max_y + pad);
    const int bw = x1 - x0 + 1, bh = y1 - y0 + 1;
    work += static_cast<std::size_t>(bw) * bh;
    if (work > budget) break;
    polys_[p] = IndexedPolygon(views[p], ext.min_y, ext.max_y);  // bands where grid cells need them
    state.assign(static_cast<std::size_t>(bw) * bh, 0);
    const PolygonView& v = views[p];
    v.for_each_edge([&](const Vec2& a, const Vec2& c, int) {
      const double lx = std::min(a.x, c.x) - pad, hx = std::max(a.x, c.x) + pad;
      const double ly = std::min(a.y, c.y) - pad, hy = std::max(a.y, c.y) + pad;
      if (work > budget || !(hx >= ext.min_x && lx <= ext.max_x && hy >= ext.min_y && ly <= ext.max_y)) return;
      const int ex0 = cx_of(lx), ex1 = cx_of(hx), ey0 = cy_of(ly), ey1 = cy_of(hy);
      work += static_cast<std::size_t>(ex1 - ex0 + 1) * static_cast<std::size_t>(ey1 - ey0 + 1);
      if (work > budget) return;
      for (int gy = ey0; gy <= ey1; ++gy)
        for (int gx = ex0; gx <= ex1; ++gx) state[static_cast<std::size_t>(gy - y0) * bw + (gx - x0)] = 1;
    });
    if (work > budget) break;
    // classify the non-boundary cells; a run of them shares one state, taken from the cell below when that
    // one is a non-boundary cell too (their shared side touches no edge), else from one exact test
    constexpr std::uint8_t kBoundary = 1, kOutside = 2, kInside = 3;
    const std::int32_t id = static_cast<std::int32_t>(p);
    for (int gy = y0; gy <= y1; ++gy) {
      std::uint8_t run = 0;  // state of the current run of non-boundary cells (0: not yet known)
      std::uint8_t* row = state.data() + static_cast<std::size_t>(gy - y0) * bw;
      const std::uint8_t* below = gy > y0 ? row - bw : nullptr;
      for (int gx = x0; gx <= x1; ++gx) {
        const auto cell = static_cast<std::uint32_t>(static_cast<std::size_t>(gy) * grid_nx_ + gx);
        std::uint8_t& st = row[gx - x0];
        if (st == kBoundary) {
          entries.emplace_back(cell, id);  // boundary: exact test
          run = 0;
          continue;
        }
        if (run == 0) {
          const std::uint8_t b = below ? below[gx - x0] : 0;
          if (b == kOutside || b == kInside) {
            run = b;
          } else {
            const Vec2 centre{grid_x0_ + (gx + 0.5) * grid_cell_, grid_y0_ + (gy + 0.5) * grid_cell_};
            run = polys_[p].locate(centre) > 0 ? kInside : kOutside;
          }
        }
        st = run;
        if (run == kInside) entries.emplace_back(cell, ~id);  // wholly inside
      }
    }
  }
  if (work > budget) {  // over budget: no grid, no bands (the walk reads the polygons' views only)
    grid_nx_ = grid_ny_ = 0;
    for (std::size_t p = 0; p < np; ++p) polys_[p] = IndexedPolygon::unbanded(views[p]);
    return;
  }
  grid_start_.assign(ncells + 1, 0);
  for (const auto& e : entries) ++grid_start_[e.first + 1];
  for (std::size_t c = 0; c < ncells; ++c) grid_start_[c + 1] += grid_start_[c];
  grid_items_.resize(entries.size());
  std::vector<std::int64_t> fill(grid_start_.begin(), grid_start_.end() - 1);
  for (const auto& e : entries) grid_items_[static_cast<std::size_t>(fill[e.first]++)] = e.second;
}

/// hits = the map polygons strictly containing p (classified grid, exact test in boundary cells).
// flatten: the polygon tests inlined into the query loop, the hot path of many proposals (GCC and Clang)
[[gnu::flatten]] void MapIndex::point_hits(const Vec2& p, std::vector<int>& hits) const {
  hits.clear();
  const double fx = (p.x - grid_x0_) / grid_cell_, fy = (p.y - grid_y0_) / grid_cell_;  // floor = truncation >= 0
  if (!(fx >= 0.0 && fy >= 0.0 && fx < grid_nx_ && fy < grid_ny_)) {
    // outside the grid (or no grid): the exact test against every polygon (its box test first)
    for (std::size_t poly = 0; poly < polys_.size(); ++poly)
      if (polys_[poly].contains_strict(p)) hits.push_back(static_cast<int>(poly));
    return;
  }
  const std::size_t c = static_cast<std::size_t>(fy) * grid_nx_ + static_cast<std::size_t>(fx);
  for (std::int64_t i = grid_start_[c]; i < grid_start_[c + 1]; ++i) {
    const int item = grid_items_[i];
    if (item < 0) hits.push_back(~item);
    else if (polys_[item].contains_strict(p)) hits.push_back(item);
  }
}

bool MapIndex::in_intersection(const Vec2& p) const {
  for (int poly : intersection_polys_)
    if (polys_[poly].contains_strict(p)) return true;
  return false;
}

/// The ego-area flags of every state: by the map grid, or by one pass over the map polygons.
void MapIndex::areas(const std::vector<EgoCoords>& coords, EgoAreas& out) const {
  if (grid_nx_ > 0) areas_by_grid(coords, out);
  else areas_by_polygon(coords, out);
}

void MapIndex::areas_by_grid(const std::vector<EgoCoords>& coords, EgoAreas& out) const {
  const Scene& sc = *scene_;
  const int n = static_cast<int>(coords.size());
  out.reset(coords.size());
  std::vector<int> hits, lanes;
  for (int k = 0; k < n; ++k) {
    lanes.clear();
    bool corner_drivable[4] = {false, false, false, false};
    for (int c = 0; c < 4; ++c) {
      point_hits(coords[k][c], hits);
      for (int p : hits) {
        const int l = sc.map_layer[p];
        if (l == layer::LANE || l == layer::LANE_CONNECTOR) lanes.push_back(p);
        if (l == layer::ROADBLOCK || l == layer::INTERSECTION || l == layer::DRIVABLE_AREA || l == layer::CARPARK_AREA)
          corner_drivable[c] = true;
      }
    }
    // lanes holds one entry per (corner, lane) containment: count distinct lanes and any lane with all 4
    std::sort(lanes.begin(), lanes.end());
    int distinct = 0;
    bool single_lane = false;
    for (std::size_t i = 0; i < lanes.size();) {
      std::size_t j = i;
      while (j < lanes.size() && lanes[j] == lanes[i]) ++j;
      ++distinct;
      if (j - i == 4) single_lane = true;
      i = j;
    }
    out.multiple[k] = distinct > 1 && !single_lane;
    out.nondrivable[k] = !(corner_drivable[0] && corner_drivable[1] && corner_drivable[2] && corner_drivable[3]);
    point_hits(coords[k][4], hits);
    bool on_route = false, inter = false;
    for (int p : hits) {
      on_route = on_route || sc.map_on_route[p];
      inter = inter || sc.map_layer[p] == layer::INTERSECTION;  // = in_intersection(centre)
    }
    out.oncoming[k] = !on_route;
    out.centre_in_inter[k] = inter;
  }
}

}  // namespace mojito::scoring
