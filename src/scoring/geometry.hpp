// Planar geometry primitives with shapely / GEOS semantics, as the NAVSIM scorer uses them
// (docs/navsim_scoring.md §4). The banded point-in-polygon index is in indexed_polygon.hpp, the centerline in
// polyline.hpp.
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

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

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

/// The box of n points: the min / max of AABB::expand, in locals (the compiler cannot keep a struct's
/// members in registers across the loop's loads); with SSE2, x and y in one register: min_pd(v, lo) is
/// v < lo ? v : lo and max_pd(v, hi) is v > hi ? v : hi, lane for lane the std::min(lo, v) /
/// std::max(hi, v) of the scalar loop.
inline AABB box_of(const Vec2* v, std::size_t n) {
  AABB b;
#if defined(__SSE2__)
  static_assert(sizeof(Vec2) == 2 * sizeof(double), "Vec2 must be two packed doubles");
  __m128d lo = _mm_set_pd(b.min_y, b.min_x), hi = _mm_set_pd(b.max_y, b.max_x);
  for (std::size_t i = 0; i < n; ++i) {
    const __m128d p = _mm_loadu_pd(&v[i].x);
    lo = _mm_min_pd(p, lo);
    hi = _mm_max_pd(p, hi);
  }
  alignas(16) double l[2], h[2];
  _mm_store_pd(l, lo);
  _mm_store_pd(h, hi);
  b.min_x = l[0], b.min_y = l[1], b.max_x = h[0], b.max_y = h[1];
#else
  double x0 = b.min_x, y0 = b.min_y, x1 = b.max_x, y1 = b.max_y;
  for (std::size_t i = 0; i < n; ++i) {
    x0 = std::min(x0, v[i].x), y0 = std::min(y0, v[i].y);
    x1 = std::max(x1, v[i].x), y1 = std::max(y1, v[i].y);
  }
  b.min_x = x0, b.min_y = y0, b.max_x = x1, b.max_y = y1;
#endif
  return b;
}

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

}  // namespace mojito::scoring
