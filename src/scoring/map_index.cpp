#include "scoring/map_index.hpp"

#include <algorithm>
#include <cmath>

#include "scoring/scorer.hpp"

namespace mojito::scoring {

MapIndex::MapIndex(const PolygonSet& set, int cells) {
  const std::size_t np = set.size();
  views_.resize(np);
  AABB all;
  for (std::size_t p = 0; p < np; ++p) {
    views_[p] = set.view(p);
    all.expand({views_[p].box.min_x, views_[p].box.min_y});
    all.expand({views_[p].box.max_x, views_[p].box.max_y});
  }
  if (np == 0) return;
  const double w = std::max(all.max_x - all.min_x, 1e-6), h = std::max(all.max_y - all.min_y, 1e-6);
  cell_ = std::max(std::max(w, h) / std::max(cells, 1), 0.25);
  nx_ = std::max(1, static_cast<int>(std::ceil(w / cell_)));
  ny_ = std::max(1, static_cast<int>(std::ceil(h / cell_)));
  x0_ = all.min_x;
  y0_ = all.min_y;
  // pad edge boxes far beyond the rounding of the cell-index arithmetic (ulp of the coordinates)
  const double extent = std::max({1.0, std::fabs(all.min_x), std::fabs(all.max_x), std::fabs(all.min_y), std::fabs(all.max_y)});
  const double pad = 1e-9 * extent + 1e-9;
  auto cx_of = [&](double x) { return std::clamp(static_cast<int>(std::floor((x - x0_) / cell_)), 0, nx_ - 1); };
  auto cy_of = [&](double y) { return std::clamp(static_cast<int>(std::floor((y - y0_) / cell_)), 0, ny_ - 1); };

  last_col_.resize(np);
  edges_.reserve(set.xy.size());
  std::vector<std::uint32_t> item_cell;           // cell of each item of `unsorted`, in emission order
  std::vector<Item> unsorted;
  std::vector<std::uint32_t> start, fill, local;  // per polygon: CSR of edge ids over the cells of its box
  std::vector<std::uint8_t> parity;               // per ring: parity of the crossings right of the sweep
  for (std::size_t p = 0; p < np; ++p) {
    const PolygonView& v = views_[p];
    const int x0 = cx_of(v.box.min_x - pad), x1 = cx_of(v.box.max_x + pad);
    const int y0 = cy_of(v.box.min_y - pad), y1 = cy_of(v.box.max_y + pad);
    last_col_[p] = x1;
    const int bw = x1 - x0 + 1, bh = y1 - y0 + 1;
    const std::size_t first_edge = edges_.size();
    for (std::int64_t r = v.first_ring; r < v.end_ring; ++r) {
      const Vec2* ring = v.ring(r);
      const std::size_t n = v.ring_size(r);
      for (std::size_t i = 0; i < n; ++i) {
        const Vec2& a = ring[i];
        const Vec2& b = ring[i + 1 == n ? 0 : i + 1];
        edges_.push_back({a, b, static_cast<int>(r - v.first_ring), cx_of(std::min(a.x, b.x) - pad)});
      }
    }
    // every cell of an edge's padded box holds the edge (two passes: count, then fill)
    start.assign(static_cast<std::size_t>(bw) * bh + 1, 0);
    auto for_each_cell = [&](const Edge& e, auto&& fn) {
      const int ex1 = cx_of(std::max(e.a.x, e.b.x) + pad);
      const int ey0 = cy_of(std::min(e.a.y, e.b.y) - pad), ey1 = cy_of(std::max(e.a.y, e.b.y) + pad);
      for (int gy = ey0; gy <= ey1; ++gy)
        for (int gx = e.col0; gx <= ex1; ++gx) fn(static_cast<std::size_t>(gy - y0) * bw + (gx - x0));
    };
    for (std::size_t id = first_edge; id < edges_.size(); ++id) for_each_cell(edges_[id], [&](std::size_t c) { ++start[c + 1]; });
    for (std::size_t c = 0; c + 1 < start.size(); ++c) start[c + 1] += start[c];
    fill.assign(start.begin(), start.end() - 1);
    local.resize(start.back());
    for (std::size_t id = first_edge; id < edges_.size(); ++id)
      for_each_cell(edges_[id], [&](std::size_t c) { local[fill[c]++] = static_cast<std::uint32_t>(id); });

    // sweep each row right to left along the row's centre line: a cell without edges is inside iff the
    // crossings to its right (each edge counted once, at its first column) are odd for the exterior and
    // even for every hole. Edges cannot straddle such a cell, so every point left of an edge on the centre
    // line (here one left of the whole box, half a cell or more from every edge) sees the same crossing.
    const int rings = static_cast<int>(v.end_ring - v.first_ring);
    parity.resize(static_cast<std::size_t>(rings));
    const std::int32_t id = static_cast<std::int32_t>(p);
    for (int gy = y0; gy <= y1; ++gy) {
      std::fill(parity.begin(), parity.end(), 0);
      const Vec2 q{x0_ + (x0 - 0.5) * cell_, y0_ + (gy + 0.5) * cell_};
      for (int gx = x1; gx >= x0; --gx) {
        const std::size_t lc = static_cast<std::size_t>(gy - y0) * bw + (gx - x0);
        const auto cell = static_cast<std::uint32_t>(static_cast<std::size_t>(gy) * nx_ + gx);
        if (start[lc + 1] > start[lc]) {
          Item it{id, false, static_cast<std::uint32_t>(cell_edges_.size()), 0};
          for (std::uint32_t k = start[lc]; k < start[lc + 1]; ++k) {
            const Edge& e = edges_[local[k]];
            cell_edges_.push_back(local[k]);
            if (e.col0 == gx && edge_crossing(e.a, e.b, q) > 0) parity[e.ring] ^= 1;
          }
          it.edge_end = static_cast<std::uint32_t>(cell_edges_.size());
          unsorted.push_back(it);
          item_cell.push_back(cell);
          continue;
        }
        bool inside = parity[0] == 1;
        for (int r = 1; r < rings && inside; ++r) inside = parity[r] == 0;
        if (inside) {
          unsorted.push_back({id, true});
          item_cell.push_back(cell);
        }
      }
    }
  }
  // counting sort by cell (stable: a cell's items stay in polygon order)
  const std::size_t ncells = static_cast<std::size_t>(nx_) * ny_;
  cell_start_.assign(ncells + 1, 0);
  for (std::uint32_t c : item_cell) ++cell_start_[c + 1];
  for (std::size_t c = 0; c < ncells; ++c) cell_start_[c + 1] += cell_start_[c];
  items_.resize(unsorted.size());
  fill.assign(cell_start_.begin(), cell_start_.end() - 1);
  for (std::size_t i = 0; i < unsorted.size(); ++i) items_[fill[item_cell[i]]++] = unsorted[i];
}

bool MapIndex::cell_of(const Vec2& p, int& cx, int& cy) const {
  const double fx = std::floor((p.x - x0_) / cell_), fy = std::floor((p.y - y0_) / cell_);
  if (!(fx >= 0.0 && fy >= 0.0 && fx < nx_ && fy < ny_)) return false;
  cx = static_cast<int>(fx);
  cy = static_cast<int>(fy);
  return true;
}

const MapIndex::Item* MapIndex::find(std::size_t cell, int poly) const {
  for (std::uint32_t i = cell_start_[cell]; i < cell_start_[cell + 1]; ++i)
    if (items_[i].poly == poly) return &items_[i];
  return nullptr;
}

int MapIndex::locate_boundary(int poly, const Vec2& p, int cx, int cy) const {
  // GEOS RayCrossingCounter over the edges of the cells (cx .. ) of row cy, each edge once (at its first
  // column >= cx). Edges left of cell cx, or outside the row, cannot cross the ray. For a one-ring polygon
  // the walk stops at the first cell without an edge: the ray's remaining crossings are those of a point
  // of that cell, whose location the cell's state gives. With holes, it runs to the end of the box.
  const int rings = static_cast<int>(views_[poly].end_ring - views_[poly].first_ring);
  int counts_small[8] = {0, 0, 0, 0, 0, 0, 0, 0};
  std::vector<int> counts_big;
  int* counts = counts_small;
  if (rings > 8) {
    counts_big.assign(static_cast<std::size_t>(rings), 0);
    counts = counts_big.data();
  }
  const std::size_t row = static_cast<std::size_t>(cy) * nx_;
  bool rest_inside = false;  // location of the rest of the ray (one ring): the first edgeless cell's state
  for (int g = cx; g <= last_col_[poly]; ++g) {
    const Item* it = find(row + g, poly);
    if (it == nullptr || it->inside) {
      if (rings == 1) {
        rest_inside = it != nullptr;
        break;
      }
      continue;
    }
    for (std::uint32_t k = it->edge_begin; k < it->edge_end; ++k) {
      const Edge& e = edges_[cell_edges_[k]];
      if (std::max(e.col0, cx) != g) continue;
      const int c = edge_crossing(e.a, e.b, p);
      if (c < 0) return 0;
      counts[e.ring] += c;
    }
  }
  if (rings == 1) return ((counts[0] & 1) != 0) != rest_inside ? 1 : -1;
  if (!(counts[0] & 1)) return -1;
  for (int r = 1; r < rings; ++r)
    if (counts[r] & 1) return -1;
  return 1;
}

void MapIndex::hits(const Vec2& p, std::vector<int>& out) const {
  out.clear();
  if (nx_ == 0) return;
  int cx, cy;
  if (!cell_of(p, cx, cy)) {
    // outside the grid: only polygons whose (padded) boxes reach here, i.e. none, unless on the far border
    for (std::size_t poly = 0; poly < views_.size(); ++poly)
      if (views_[poly].contains_strict(p)) out.push_back(static_cast<int>(poly));
    return;
  }
  const std::size_t c = static_cast<std::size_t>(cy) * nx_ + cx;
  for (std::uint32_t i = cell_start_[c]; i < cell_start_[c + 1]; ++i) {
    const Item& it = items_[i];
    if (it.inside || locate_boundary(it.poly, p, cx, cy) > 0) out.push_back(it.poly);
  }
}

bool MapIndex::contains(int poly, const Vec2& p) const {
  if (nx_ == 0) return false;
  int cx, cy;
  if (!cell_of(p, cx, cy)) return views_[poly].contains_strict(p);
  const Item* it = find(static_cast<std::size_t>(cy) * nx_ + cx, poly);
  if (it == nullptr) return false;
  return it->inside || locate_boundary(poly, p, cx, cy) > 0;
}

}  // namespace mojito::scoring
