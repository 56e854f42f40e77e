// MapIndex's walk: the ego-area flags without an index (MapIndex::Region::kNone, and the fallback of a map
// over the grid's budget). Same answers as the grid (map_index.cpp).
#include <algorithm>
#include <limits>

#include "scoring/map_index.hpp"

namespace mojito::scoring {

/// The same flags without an index: each map polygon that some rule reads is visited once, its edges walked
/// once for all the query points in its box that the flags still need. A point's strict containment is decided
/// from edge_crossing over the edges whose closed y-range holds the point (every other edge gives 0 for it: the
/// same ring crossing count and boundary test as PolygonView::locate), so the answers equal point_hits'.
///
/// Every flag only ever turns on, so a point stops being tested once its flags are settled: a corner once it
/// is known in a drivable polygon and its state has a lane holding all four corners (then `multiple` is false
/// whatever the other lanes), a centre once it is known on route (and, v2, in an intersection; v1 reads no
/// centre_in_inter). Settled points leave the sorted list in batches.
void MapIndex::areas_by_polygon(const std::vector<EgoCoords>& coords, EgoAreas& out) const {
  const Scene& sc = *scene_;
  const int n = static_cast<int>(coords.size());
  const int q = 5 * n;  // point id 5k + c: corner c < 4 or centre (c = 4) of state k
  out.reset(coords.size());
  struct Point {
    double y, x;
    int id, k;  // id 5k + c
  };
  std::vector<Point> order(static_cast<std::size_t>(q));  // by y (then id)
  for (int k = 0; k < n; ++k)
    for (int c = 0; c < 5; ++c) order[5 * k + c] = {coords[k][c].y, coords[k][c].x, 5 * k + c, k};
  std::sort(order.begin(), order.end(), [](const Point& a, const Point& b) { return a.y < b.y || (a.y == b.y && a.id < b.id); });
  // the closed box of all the points: a polygon whose box misses it holds none of them
  double all_x0 = std::numeric_limits<double>::infinity(), all_x1 = -all_x0;
  for (const Point& pt : order) all_x0 = std::min(all_x0, pt.x), all_x1 = std::max(all_x1, pt.x);
  const double all_y0 = q > 0 ? order.front().y : 0.0, all_y1 = q > 0 ? order.back().y : 0.0;
  const bool need_inter = version_ == Version::V2;  // centre_in_inter: v2's DDC and LK only
  std::vector<std::uint8_t> corner_drivable(static_cast<std::size_t>(q), 0), on_route(n, 0), distinct(n, 0), all4(n, 0);
  std::vector<std::uint8_t> lane_corners(n, 0);
  std::uint8_t* const centre_inter = out.centre_in_inter.data();
  const auto settled = [&](const Point& pt) {
    if (pt.id - 5 * pt.k < 4) return corner_drivable[pt.id] && all4[pt.k];
    return on_route[pt.k] && (!need_inter || centre_inter[pt.k]);
  };
  int newly_settled = 0;        // flags turned on since the list was last compacted
  std::vector<int> cand;        // candidate point ids of one polygon, by y
  std::vector<Vec2> pts;        // their coordinates
  std::vector<int> touched;     // states with a corner in the current lane
  std::vector<std::uint8_t> state;  // bit 0: ring parity, bit 1: on a boundary, bit 2: inside exterior, bit 3: in a hole
  cand.reserve(static_cast<std::size_t>(q)), pts.reserve(static_cast<std::size_t>(q)), state.reserve(static_cast<std::size_t>(q));
  const auto y_less = [](const Point& e, double y) { return e.y < y; };
  std::vector<std::size_t> bucket_start;  // first point of each y bucket (or of a later one)
  for (std::size_t p = 0; p < polys_.size() && !order.empty(); ++p) {
    const int l = sc.map_layer[p];
    const bool lane = l == layer::LANE || l == layer::LANE_CONNECTOR;
    const bool drivable = l == layer::ROADBLOCK || l == layer::INTERSECTION || l == layer::DRIVABLE_AREA || l == layer::CARPARK_AREA;
    const bool route = sc.map_on_route[p] != 0, inter = need_inter && l == layer::INTERSECTION;
    if (!(lane || drivable || route || inter)) continue;
    const PolygonView& v = polys_[p].view();
    const AABB& box = v.box;
    if (box.max_x < all_x0 || box.min_x > all_x1 || box.max_y < all_y0 || box.min_y > all_y1) continue;
    // the points in the closed box whose flags this polygon can still change, in y order
    cand.clear(), pts.clear();
    double min_x = std::numeric_limits<double>::infinity();
    for (auto it = std::lower_bound(order.begin(), order.end(), box.min_y, y_less); it != order.end() && it->y <= box.max_y; ++it) {
      if (!(it->x >= box.min_x && it->x <= box.max_x)) continue;
      const bool needed = it->id - 5 * it->k < 4
                              ? (lane ? !all4[it->k] : drivable && !corner_drivable[it->id])
                              : (route && !on_route[it->k]) || (inter && !centre_inter[it->k]);
      if (!needed) continue;
      cand.push_back(it->id), pts.push_back({it->x, it->y});
      min_x = std::min(min_x, it->x);
    }
    if (cand.empty()) continue;
    const std::size_t m = cand.size();
    const double min_y = pts.front().y, max_y = pts.back().y;
    state.assign(m, 0);
    // y buckets of the points, so that an edge finds its first point (y >= its low end) in O(1)
    const int nb = static_cast<int>(std::min<std::size_t>(m, 64));
    const double inv_h = max_y > min_y ? nb / (max_y - min_y) : 0.0;
    const auto bucket_of = [&](double y) {  // y >= min_y
      return std::min(static_cast<int>((y - min_y) * inv_h), nb - 1);
    };
    bucket_start.assign(static_cast<std::size_t>(nb) + 1, m);
    for (std::size_t j = m; j-- > 0;) bucket_start[bucket_of(pts[j].y)] = j;
    for (int b = nb - 1; b >= 0; --b) bucket_start[b] = std::min(bucket_start[b], bucket_start[b + 1]);
    for (std::int64_t r = v.first_ring; r < v.end_ring; ++r) {
      const Vec2* ring = v.ring(r);
      const std::size_t nr = v.ring_size(r);
      for (std::size_t i = 0; i < nr; ++i) {
        const Vec2& a = ring[i];
        const Vec2& b = ring[i + 1 == nr ? 0 : i + 1];
        const double ylo = std::min(a.y, b.y), yhi = std::max(a.y, b.y);
        if (yhi < min_y || ylo > max_y || std::max(a.x, b.x) < min_x) continue;  // 0 for every point
        std::size_t j = ylo <= min_y ? 0 : bucket_start[bucket_of(ylo)];
        while (j < m && pts[j].y < ylo) ++j;
        for (; j < m && pts[j].y <= yhi; ++j) {
          const int c = edge_crossing(a, b, pts[j]);
          if (c < 0) state[j] |= 2;
          else state[j] ^= static_cast<std::uint8_t>(c);
        }
      }
      // fold the ring's parity: the exterior's makes a point inside, a hole's outside
      const std::uint8_t bit = r == v.first_ring ? 4 : 8;
      for (std::uint8_t& st : state) {
        if (st & 1) st = static_cast<std::uint8_t>((st & ~1) | bit);
      }
    }
    touched.clear();
    for (std::size_t j = 0; j < m; ++j) {
      if ((state[j] & 0xE) != 4) continue;  // strictly inside: inside the exterior, on no boundary, in no hole
      const int id = cand[j], k = id / 5, c = id - 5 * k;
      if (c == 4) {
        if (route && !on_route[k]) on_route[k] = 1, ++newly_settled;
        if (inter && !centre_inter[k]) centre_inter[k] = 1, ++newly_settled;
      } else if (lane) {
        if (lane_corners[k]++ == 0) touched.push_back(k);
      } else if (!corner_drivable[id]) {
        corner_drivable[id] = 1, ++newly_settled;
      }
    }
    for (int k : touched) {
      distinct[k] = static_cast<std::uint8_t>(std::min(distinct[k] + 1, 2));
      if (lane_corners[k] == 4) all4[k] = 1, ++newly_settled;
      lane_corners[k] = 0;
    }
    if (newly_settled >= 16) {  // drop the settled points (the order of the others is kept)
      order.erase(std::remove_if(order.begin(), order.end(), settled), order.end());
      newly_settled = 0;
    }
  }
  for (int k = 0; k < n; ++k) {
    out.multiple[k] = distinct[k] > 1 && !all4[k];
    const std::uint8_t* d = corner_drivable.data() + 5 * k;
    out.nondrivable[k] = !(d[0] && d[1] && d[2] && d[3]);
    out.oncoming[k] = !on_route[k];
  }
}

}  // namespace mojito::scoring
