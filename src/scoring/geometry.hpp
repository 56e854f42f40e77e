// Planar geometry with shapely / GEOS semantics, as the NAVSIM scorer uses it (navsim_scoring.md §4).
//
// - Polygons may be non-convex and have holes. `intersects` counts touching boundaries (closed sets);
//   `contains_strict` is the interior test of shapely.vectorized.contains / "within" (a point on the
//   boundary is outside).
// - Polyline projection and distance follow GEOS LengthIndexOfPoint / Distance::pointToSegment, including
//   the handling of zero-length segments (duplicated vertices at lane joins).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

namespace mojito::scoring {

struct Vec2 {
  double x = 0.0, y = 0.0;
};

struct AABB {
  double min_x = std::numeric_limits<double>::infinity(), min_y = std::numeric_limits<double>::infinity();
  double max_x = -std::numeric_limits<double>::infinity(), max_y = -std::numeric_limits<double>::infinity();
  void expand(const Vec2& p) {
    min_x = std::min(min_x, p.x), min_y = std::min(min_y, p.y);
    max_x = std::max(max_x, p.x), max_y = std::max(max_y, p.y);
  }
  bool overlaps(const AABB& o) const {
    return min_x <= o.max_x && o.min_x <= max_x && min_y <= o.max_y && o.min_y <= max_y;
  }
  bool contains(const Vec2& p) const { return p.x >= min_x && p.x <= max_x && p.y >= min_y && p.y <= max_y; }
};

/// Sign of the orientation of (a, b, c): +1 counter-clockwise, -1 clockwise, 0 collinear.
inline int orientation(const Vec2& a, const Vec2& b, const Vec2& c) {
  const double det_left = (b.x - a.x) * (c.y - a.y);
  const double det_right = (b.y - a.y) * (c.x - a.x);
  const double det = det_left - det_right;
  // Error bound of the double evaluation (Shewchuk's orient2d fast filter); fall back to an exact-ish
  // long double evaluation only when the sign is uncertain.
  const double bound = 3.3306690738754716e-16 * (std::fabs(det_left) + std::fabs(det_right));
  if (det > bound) return 1;
  if (-det > bound) return -1;
  const long double l = static_cast<long double>(b.x - a.x) * static_cast<long double>(c.y - a.y);
  const long double r = static_cast<long double>(b.y - a.y) * static_cast<long double>(c.x - a.x);
  const long double d = l - r;
  return d > 0 ? 1 : (d < 0 ? -1 : 0);
}

/// Whether p (collinear with a-b) lies within the closed segment's bounding box.
inline bool on_segment_box(const Vec2& a, const Vec2& b, const Vec2& p) {
  return p.x >= std::min(a.x, b.x) && p.x <= std::max(a.x, b.x) && p.y >= std::min(a.y, b.y) &&
         p.y <= std::max(a.y, b.y);
}

/// Closed segments a-b and c-d share a point.
inline bool segments_intersect(const Vec2& a, const Vec2& b, const Vec2& c, const Vec2& d) {
  const int o1 = orientation(a, b, c), o2 = orientation(a, b, d);
  const int o3 = orientation(c, d, a), o4 = orientation(c, d, b);
  if (o1 != o2 && o3 != o4 && o1 * o2 <= 0 && o3 * o4 <= 0) {
    if (o1 != 0 || o2 != 0) return true;
  }
  if (o1 == 0 && on_segment_box(a, b, c)) return true;
  if (o2 == 0 && on_segment_box(a, b, d)) return true;
  if (o3 == 0 && on_segment_box(c, d, a)) return true;
  if (o4 == 0 && on_segment_box(c, d, b)) return true;
  return false;
}

/// One edge p1-p2 of GEOS RayCrossingCounter for a ray from p towards +x: -1 if p lies on the edge,
/// 1 if the ray crosses it, 0 otherwise.
inline int edge_crossing(const Vec2& p1, const Vec2& p2, const Vec2& p) {
  if (p1.x < p.x && p2.x < p.x) return 0;  // segment strictly left of the point
  if (p.x == p2.x && p.y == p2.y) return -1;
  if (p1.y == p.y && p2.y == p.y) {  // horizontal segment at the point's height
    double lo = p1.x, hi = p2.x;
    if (lo > hi) std::swap(lo, hi);
    return (p.x >= lo && p.x <= hi) ? -1 : 0;
  }
  if ((p1.y > p.y && p2.y <= p.y) || (p2.y > p.y && p1.y <= p.y)) {
    int orient = orientation(p1, p2, p);
    if (orient == 0) return -1;
    if (p2.y < p1.y) orient = -orient;
    return orient > 0 ? 1 : 0;
  }
  return 0;
}

/// Location of a point relative to one closed ring: 1 inside, 0 on the boundary, -1 outside.
inline int ring_location(const Vec2* ring, std::size_t n, const Vec2& p) {
  int crossings = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const int c = edge_crossing(ring[i], ring[i + 1 == n ? 0 : i + 1], p);
    if (c < 0) return 0;
    crossings += c;
  }
  return (crossings & 1) ? 1 : -1;
}

/// A polygon (exterior + holes), as a view into flat vertex storage.
struct PolygonView {
  const Vec2* xy = nullptr;           // all vertices of the set
  const std::int64_t* ring_start = nullptr;  // ring offsets into xy
  std::int64_t first_ring = 0, end_ring = 0;  // rings [first_ring, end_ring) of this polygon
  AABB box;

  const Vec2* ring(std::int64_t r) const { return xy + ring_start[r]; }
  std::size_t ring_size(std::int64_t r) const { return static_cast<std::size_t>(ring_start[r + 1] - ring_start[r]); }

  /// Calls fn(a, b, ring) for every edge a -> b of every ring (closing edges included; ring 0 the exterior).
  template <class Fn>
  void for_each_edge(Fn&& fn) const {
    for (std::int64_t r = first_ring; r < end_ring; ++r) {
      const Vec2* pts = ring(r);
      const std::size_t n = ring_size(r);
      for (std::size_t i = 0; i < n; ++i) fn(pts[i], pts[i + 1 == n ? 0 : i + 1], static_cast<int>(r - first_ring));
    }
  }

  /// 1 interior, 0 boundary, -1 exterior (holes are exterior, their rings boundary).
  int locate(const Vec2& p) const {
    if (!box.contains(p)) return -1;
    const int ext = ring_location(ring(first_ring), ring_size(first_ring), p);
    if (ext <= 0) return ext;
    for (std::int64_t r = first_ring + 1; r < end_ring; ++r) {
      const int h = ring_location(ring(r), ring_size(r), p);
      if (h == 0) return 0;
      if (h > 0) return -1;
    }
    return 1;
  }
  bool contains_strict(const Vec2& p) const { return locate(p) > 0; }
};

/// A polygon with its edges bucketed into horizontal bands, so that locating a point visits only the
/// edges whose y-range contains it (same answers as PolygonView::locate, in O(V / bands)).
///
/// An `unbanded` one keeps only the view (no allocation) and locates by visiting every edge: for polygons
/// that queries rarely reach (outside a scene's indexed region).
class IndexedPolygon {
 public:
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
    for_each_edge([&](const Edge&, int b0, int b1) {
      for (int b = b0; b <= b1; ++b) ++band_start_[b + 1];
    });
    for (int b = 0; b < bands_; ++b) band_start_[b + 1] += band_start_[b];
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
    return std::min(static_cast<int>(f), bands_ - 1);
  }
  PolygonView view_;
  double y0_ = 0.0, y1_ = 0.0, band_h_ = 1.0;
  int bands_ = 1, rings_ = 1;
  std::vector<std::size_t> band_start_;
  std::vector<Edge> edges_;
};

/// A small simple polygon given by its vertices (ego boxes, agent boxes): convex or not, no holes.
template <std::size_t N>
struct SmallPolygon {
  std::array<Vec2, N> v;
  AABB box;
  void finish() {
    box = AABB();
    for (const Vec2& p : v) box.expand(p);
  }
};

/// Whether a simple polygon (vertices `a`, na of them, no holes) and a polygon with holes share a point.
inline bool intersects(const Vec2* a, std::size_t na, const AABB& abox, const PolygonView& b) {
  if (!abox.overlaps(b.box)) return false;
  // any boundary crossing or touch
  for (std::int64_t r = b.first_ring; r < b.end_ring; ++r) {
    const Vec2* ring = b.ring(r);
    const std::size_t nb = b.ring_size(r);
    for (std::size_t i = 0, j = na - 1; i < na; j = i++) {
      const Vec2& p0 = a[j];
      const Vec2& p1 = a[i];
      AABB eb;
      eb.expand(p0), eb.expand(p1);
      for (std::size_t k = 0, l = nb - 1; k < nb; l = k++) {
        const Vec2& q0 = ring[l];
        const Vec2& q1 = ring[k];
        if (std::max(q0.x, q1.x) < eb.min_x || std::min(q0.x, q1.x) > eb.max_x ||
            std::max(q0.y, q1.y) < eb.min_y || std::min(q0.y, q1.y) > eb.max_y)
          continue;
        if (segments_intersect(p0, p1, q0, q1)) return true;
      }
    }
  }
  // no boundary contact: one lies inside the other (or they are disjoint)
  if (b.locate(a[0]) >= 0) return true;
  const Vec2 q = b.ring(b.first_ring)[0];
  return ring_location(a, na, q) >= 0;
}

/// Two simple polygons without holes share a point.
inline bool intersects(const Vec2* a, std::size_t na, const AABB& abox, const Vec2* b, std::size_t nb,
                       const AABB& bbox) {
  if (!abox.overlaps(bbox)) return false;
  const std::int64_t rs[2] = {0, static_cast<std::int64_t>(nb)};
  PolygonView view{b, rs, 0, 1, bbox};
  return intersects(a, na, abox, view);
}

/// Closed segment p0-p1 and a simple polygon (no holes) share a point.
inline bool segment_intersects_polygon(const Vec2& p0, const Vec2& p1, const Vec2* b, std::size_t nb) {
  for (std::size_t k = 0, l = nb - 1; k < nb; l = k++)
    if (segments_intersect(p0, p1, b[l], b[k])) return true;
  return ring_location(b, nb, p0) >= 0;
}

/// Centroid of a simple polygon ring (GEOS Centroid: triangle fan from the first vertex).
inline Vec2 ring_centroid(const Vec2* r, std::size_t n) {
  const Vec2 base = r[0];
  double cx = 0.0, cy = 0.0, area2 = 0.0;
  for (std::size_t i = 0; i + 1 < n; ++i) {
    const Vec2& p1 = r[i];
    const Vec2& p2 = r[i + 1];
    const double a2 = (p1.x - base.x) * (p2.y - base.y) - (p2.x - base.x) * (p1.y - base.y);
    cx += a2 * (base.x + p1.x + p2.x);
    cy += a2 * (base.y + p1.y + p2.y);
    area2 += a2;
  }
  // closing edge back to the base contributes a zero-area triangle
  if (area2 == 0.0) {  // degenerate: mean of vertices
    Vec2 m;
    for (std::size_t i = 0; i < n; ++i) m.x += r[i].x, m.y += r[i].y;
    return {m.x / static_cast<double>(n), m.y / static_cast<double>(n)};
  }
  return {cx / 3.0 / area2, cy / 3.0 / area2};
}

/// Euclidean distance as GEOS Coordinate::distance computes it (sqrt of the sum of squares).
inline double dist(const Vec2& a, const Vec2& b) {
  const double dx = a.x - b.x, dy = a.y - b.y;
  return std::sqrt(dx * dx + dy * dy);
}

/// GEOS Distance::pointToSegment.
inline double point_segment_distance(const Vec2& p, const Vec2& a, const Vec2& b) {
  if (a.x == b.x && a.y == b.y) return dist(p, a);
  const double len2 = (b.x - a.x) * (b.x - a.x) + (b.y - a.y) * (b.y - a.y);
  const double r = ((p.x - a.x) * (b.x - a.x) + (p.y - a.y) * (b.y - a.y)) / len2;
  if (r <= 0.0) return dist(p, a);
  if (r >= 1.0) return dist(p, b);
  const double s = ((a.y - p.y) * (b.x - a.x) - (a.x - p.x) * (b.y - a.y)) / len2;
  return std::fabs(s) * std::sqrt(len2);
}

/// A polyline with cumulative lengths, for projection (shapely `project`) and distance.
class Polyline {
 public:
  Polyline() = default;
  /// with_grid = false: no segment grid (cheaper to build; distance() then visits every segment, the same
  /// minimum): for users that only project().
  explicit Polyline(std::vector<Vec2> pts, bool with_grid = true) : pts_(std::move(pts)) {
    seg_len_.resize(pts_.empty() ? 0 : pts_.size() - 1);
    for (std::size_t i = 0; i + 1 < pts_.size(); ++i)
      seg_len_[i] = dist(pts_[i + 1], pts_[i]);
    // arc length at each segment's start: the running sum of the sequential scan, value for value
    start_.resize(seg_len_.size());
    double start = 0.0;
    for (std::size_t i = 0; i < seg_len_.size(); ++i) start_[i] = start, start += seg_len_[i];
    chunk_box_.resize((seg_len_.size() + kChunk - 1) / kChunk);
    for (std::size_t i = 0; i < seg_len_.size(); ++i) {
      chunk_box_[i / kChunk].expand(pts_[i]);
      chunk_box_[i / kChunk].expand(pts_[i + 1]);
    }
    if (with_grid) build_grid();
  }

  /// Arc length of the nearest point (GEOS LengthIndexOfPoint::indexOfFromStart: the first segment at the
  /// least distance). Chunks of kChunk segments whose box is clearly farther than some vertex (or than the
  /// nearest segment so far) are skipped: their segments' distances exceed the least one, so the first
  /// segment attaining it, and the result, are those of the scan over every segment.
  double project(const Vec2& p) const {
    const std::size_t ns = seg_len_.size(), nc = chunk_box_.size();
    // bound2: a squared distance that the least segment distance cannot exceed (a chunk's first vertex)
    double bound2 = std::numeric_limits<double>::infinity();
    for (std::size_t c = 0; c < nc; ++c) {
      const Vec2& v = pts_[c * kChunk];
      const double dx = v.x - p.x, dy = v.y - p.y;
      bound2 = std::min(bound2, dx * dx + dy * dy);
    }
    double min_dist = std::numeric_limits<double>::infinity();
    double best = 0.0;
    for (std::size_t c = 0; c < nc; ++c) {
      const AABB& b = chunk_box_[c];
      const double dx = std::max(std::max(b.min_x - p.x, p.x - b.max_x), 0.0);
      const double dy = std::max(std::max(b.min_y - p.y, p.y - b.max_y), 0.0);
      // a wide relative margin (1e-8) over the rounding of these squares and of the segment distances
      const double lim2 = std::min(bound2, min_dist * min_dist) * (1.0 + 1e-8);
      if (dx * dx + dy * dy > lim2) continue;
      const std::size_t end = std::min(ns, (c + 1) * kChunk);
      for (std::size_t i = c * kChunk; i < end; ++i) {
        const Vec2& a = pts_[i];
        const Vec2& b2 = pts_[i + 1];
        const double d = point_segment_distance(p, a, b2);
        if (d < min_dist) {
          min_dist = d;
          best = start_[i] + nearest_measure(p, a, b2, seg_len_[i]);
        }
      }
    }
    return best;
  }

  /// Euclidean distance from p to the polyline (exact minimum over all segments; a uniform grid of the
  /// segments' boxes is searched in rings around p until no farther cell can hold a closer segment).
  double distance(const Vec2& p) const {
    if (seg_len_.empty()) return dist(p, pts_[0]);
    const double fx = std::floor((p.x - gx0_) / cell_), fy = std::floor((p.y - gy0_) / cell_);
    if (!(fx >= 0.0 && fy >= 0.0 && fx < nx_ && fy < ny_)) return distance_all(p);
    const int cx = static_cast<int>(fx), cy = static_cast<int>(fy);
    double best = std::numeric_limits<double>::infinity();
    const int max_ring = std::max(nx_, ny_);
    for (int r = 0; r <= max_ring; ++r) {
      for (int y = cy - r; y <= cy + r; ++y) {
        if (y < 0 || y >= ny_) continue;
        const bool edge_row = (y == cy - r || y == cy + r);
        for (int x = cx - r; x <= cx + r; x += (edge_row || r == 0) ? 1 : 2 * r) {
          if (x < 0 || x >= nx_) continue;
          const std::size_t c = static_cast<std::size_t>(y) * nx_ + x;
          for (std::size_t i = cell_start_[c]; i < cell_start_[c + 1]; ++i) {
            const std::size_t sgi = cell_items_[i];
            best = std::min(best, point_segment_distance(p, pts_[sgi], pts_[sgi + 1]));
          }
        }
      }
      // every segment not yet visited lies in cells at Chebyshev ring >= r + 1, at least r·cell away
      if (best <= r * cell_) break;
    }
    return best;
  }

  /// The same minimum by visiting every segment (reference and fallback outside the grid).
  double distance_all(const Vec2& p) const {
    double best = std::numeric_limits<double>::infinity();
    for (std::size_t i = 0; i < seg_len_.size(); ++i) best = std::min(best, point_segment_distance(p, pts_[i], pts_[i + 1]));
    return best;
  }

  std::size_t size() const { return pts_.size(); }

 private:
  static double nearest_measure(const Vec2& p, const Vec2& a, const Vec2& b, double len) {
    // GEOS LineSegment::projectionFactor; NaN for a zero-length segment (falls to the last branch)
    const double dx = b.x - a.x, dy = b.y - a.y;
    double f;
    if (p.x == a.x && p.y == a.y) f = 0.0;
    else if (p.x == b.x && p.y == b.y) f = 1.0;
    else {
      const double len2 = dx * dx + dy * dy;
      f = len2 <= 0.0 ? std::numeric_limits<double>::quiet_NaN() : ((p.x - a.x) * dx + (p.y - a.y) * dy) / len2;
    }
    if (f <= 0.0) return 0.0;
    if (f <= 1.0) return f * len;
    return len;
  }

  void build_grid() {
    if (seg_len_.empty()) return;
    AABB all;
    for (const Vec2& q : pts_) all.expand(q);
    const double w = std::max(all.max_x - all.min_x, 1e-6), h = std::max(all.max_y - all.min_y, 1e-6);
    cell_ = std::max(std::max(w, h) / 64.0, 0.5);
    nx_ = std::max(1, static_cast<int>(std::ceil(w / cell_)) + 1);
    ny_ = std::max(1, static_cast<int>(std::ceil(h / cell_)) + 1);
    gx0_ = all.min_x - cell_ / 2, gy0_ = all.min_y - cell_ / 2;
    // clamp(floor(t)) as clamp(truncate(t)): equal for every t (both clamp to 0 below 0)
    auto ix = [&](double x) { return std::clamp(static_cast<int>((x - gx0_) / cell_), 0, nx_ - 1); };
    auto iy = [&](double y) { return std::clamp(static_cast<int>((y - gy0_) / cell_), 0, ny_ - 1); };
    // two passes over the segments' boxes (count, then fill) into one CSR array, segments in order per cell
    auto for_each_cell = [&](std::size_t i, auto&& fn) {
      const Vec2& a = pts_[i];
      const Vec2& b = pts_[i + 1];
      for (int y = iy(std::min(a.y, b.y)); y <= iy(std::max(a.y, b.y)); ++y)
        for (int x = ix(std::min(a.x, b.x)); x <= ix(std::max(a.x, b.x)); ++x) fn(static_cast<std::size_t>(y) * nx_ + x);
    };
    const std::size_t ncells = static_cast<std::size_t>(nx_) * ny_;
    cell_start_.assign(ncells + 1, 0);
    for (std::size_t i = 0; i < seg_len_.size(); ++i) for_each_cell(i, [&](std::size_t c) { ++cell_start_[c + 1]; });
    for (std::size_t c = 0; c < ncells; ++c) cell_start_[c + 1] += cell_start_[c];
    cell_items_.resize(cell_start_[ncells]);
    std::vector<std::size_t> fill(cell_start_.begin(), cell_start_.end() - 1);
    for (std::size_t i = 0; i < seg_len_.size(); ++i)
      for_each_cell(i, [&](std::size_t c) { cell_items_[fill[c]++] = static_cast<std::uint32_t>(i); });
  }

  static constexpr std::size_t kChunk = 16;  // segments per chunk box (project)
  std::vector<Vec2> pts_;
  std::vector<double> seg_len_;
  std::vector<double> start_;     // arc length at each segment's start
  std::vector<AABB> chunk_box_;   // box of segments [kChunk c, kChunk (c + 1))
  double gx0_ = 0, gy0_ = 0, cell_ = 1;
  int nx_ = 0, ny_ = 0;
  std::vector<std::size_t> cell_start_;
  std::vector<std::uint32_t> cell_items_;
};

}  // namespace mojito::scoring
