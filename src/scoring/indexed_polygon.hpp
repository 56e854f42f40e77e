// A point-in-polygon index with shapely / GEOS semantics (docs/navsim_scoring.md §4): a polygon's edges
// bucketed into horizontal bands. Boundary points are not inside (contains_strict is shapely's
// `contains`), holes are exterior and their rings boundary, exactly as PolygonView::locate.
#pragma once

#include <algorithm>
#include <cstddef>
#include <limits>
#include <vector>

#include "scoring/geometry.hpp"

namespace mojito::scoring {

/// A polygon with its edges bucketed into horizontal bands, so that locating a point visits only the
/// edges whose y-range contains it (same answers as PolygonView::locate, in O(V / bands)).
///
/// An `unbanded` one keeps only the view (no allocation) and locates by visiting every edge: for polygons
/// that queries rarely reach (outside a scene's indexed region), and for polygons whose band table would
/// exceed kMaxEntriesPerEdge entries per edge (long edges crossing every band: a hostile shape), so that
/// memory stays linear in the polygon's vertex count.
///
/// Lifetime: a view into the PolygonSet it was built from, which must outlive it. Thread-safety: const
/// methods may run concurrently.
class IndexedPolygon {
 public:
  static constexpr std::size_t kMaxEntriesPerEdge = 16;  // real lanes and roadblocks need about 1-2

  IndexedPolygon() = default;
  static IndexedPolygon unbanded(const PolygonView& v) {
    IndexedPolygon p;
    p.view_ = v;
    return p;
  }
  /// Bands over the polygon's y-range, or only its part within [y_lo, y_hi] (points outside that slab are
  /// located by visiting every edge: the same answers).
  explicit IndexedPolygon(const PolygonView& v, double y_lo = -std::numeric_limits<double>::infinity(),
                          double y_hi = std::numeric_limits<double>::infinity())
      : view_(v) {
    y0_ = std::max(v.box.min_y, y_lo);
    y1_ = std::min(v.box.max_y, y_hi);
    if (!(y0_ <= y1_)) return;  // no slab: unbanded
    std::size_t nv = 0;
    v.for_each_edge([&](const Vec2& a, const Vec2& b, int) { nv += std::max(a.y, b.y) >= y0_ && std::min(a.y, b.y) <= y1_; });
    bands_ = static_cast<int>(std::clamp<std::size_t>(nv / 8, 1, 128));
    band_h_ = std::max((y1_ - y0_) / bands_, 1e-12);
    // two passes (count, then fill) into one CSR array of edges per band (edges meeting the slab)
    band_start_.assign(bands_ + 1, 0);
    auto for_each_edge = [&](auto&& fn) {
      v.for_each_edge([&](const Vec2& a, const Vec2& b, int ring) {
        const Edge e{a, b, ring};
        const double lo = std::min(e.a.y, e.b.y), hi = std::max(e.a.y, e.b.y);
        if (hi >= y0_ && lo <= y1_) fn(e, band(lo), band(hi));
      });
    };
    std::size_t edges = 0;
    for_each_edge([&](const Edge&, int b0, int b1) {
      for (int b = b0; b <= b1; ++b) ++band_start_[b + 1];
      ++edges;
    });
    for (int b = 0; b < bands_; ++b) band_start_[b + 1] += band_start_[b];
    if (band_start_[bands_] > kMaxEntriesPerEdge * edges + 64) {  // unbanded: the same answers, by every edge
      band_start_.clear();
      return;
    }
    edges_.resize(band_start_[bands_]);
    std::vector<std::size_t> fill(band_start_.begin(), band_start_.end() - 1);
    for_each_edge([&](const Edge& e, int b0, int b1) {
      for (int b = b0; b <= b1; ++b) edges_[fill[b]++] = e;
    });
    rings_ = static_cast<int>(v.end_ring - v.first_ring);
  }

  const AABB& box() const { return view_.box; }
  const PolygonView& view() const { return view_; }

  /// 1 interior, 0 boundary, -1 exterior.
  int locate(const Vec2& p) const {
    if (!view_.box.contains(p)) return -1;
    if (band_start_.empty() || !(p.y >= y0_ && p.y <= y1_)) return view_.locate(p);  // unbanded: same test
    const int b = band(p.y);
    int counts_small[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    std::vector<int> counts_big;
    int* counts = counts_small;
    if (rings_ > 8) {
      counts_big.assign(rings_, 0);
      counts = counts_big.data();
    }
    for (std::size_t i = band_start_[b]; i < band_start_[b + 1]; ++i) {
      const Edge& e = edges_[i];
      const int c = edge_crossing(e.a, e.b, p);
      if (c < 0) return 0;
      counts[e.ring] += c;
    }
    if (!(counts[0] & 1)) return -1;
    for (int r = 1; r < rings_; ++r)
      if (counts[r] & 1) return -1;
    return 1;
  }
  bool contains_strict(const Vec2& p) const { return locate(p) > 0; }

 private:
  struct Edge {
    Vec2 a, b;
    int ring;
  };
  int band(double y) const {
    const double f = (y - y0_) / band_h_;
    if (!(f > 0.0)) return 0;
    return f < bands_ ? static_cast<int>(f) : bands_ - 1;  // no int conversion of a far-away edge's f
  }
  PolygonView view_;
  double y0_ = 0.0, y1_ = 0.0, band_h_ = 1.0;
  int bands_ = 1, rings_ = 1;
  std::vector<std::size_t> band_start_;
  std::vector<Edge> edges_;
};

}  // namespace mojito::scoring
