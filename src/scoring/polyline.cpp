#include "scoring/polyline.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

namespace mojito::scoring {
namespace {

/// GEOS LineSegment::projectionFactor, clamped to the segment and scaled by its length; NaN for a
/// zero-length segment (falls to the last branch).
double nearest_measure(const Vec2& p, const Vec2& a, const Vec2& b, double len) {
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

}  // namespace

Polyline::Polyline(std::vector<Vec2> pts, bool with_grid) : pts_(std::move(pts)) {
  seg_len_.resize(pts_.empty() ? 0 : pts_.size() - 1);
  for (std::size_t i = 0; i + 1 < pts_.size(); ++i) seg_len_[i] = dist(pts_[i + 1], pts_[i]);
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

double Polyline::project(const Vec2& p) const {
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

double Polyline::distance(const Vec2& p) const {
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

double Polyline::distance_all(const Vec2& p) const {
  double best = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < seg_len_.size(); ++i) best = std::min(best, point_segment_distance(p, pts_[i], pts_[i + 1]));
  return best;
}

void Polyline::build_grid() {
  if (seg_len_.empty()) return;
  AABB all;
  for (const Vec2& q : pts_) all.expand(q);
  const double w = std::max(all.max_x - all.min_x, 1e-6), h = std::max(all.max_y - all.min_y, 1e-6);
  const double cell = std::max(std::max(w, h) / 64.0, 0.5);
  const int nx = std::max(1, static_cast<int>(std::ceil(w / cell)) + 1);
  const int ny = std::max(1, static_cast<int>(std::ceil(h / cell)) + 1);
  const double gx0 = all.min_x - cell / 2, gy0 = all.min_y - cell / 2;
  // clamp(floor(t)) as clamp(truncate(t)): equal for every t (both clamp to 0 below 0)
  auto ix = [&](double x) { return std::clamp(static_cast<int>((x - gx0) / cell), 0, nx - 1); };
  auto iy = [&](double y) { return std::clamp(static_cast<int>((y - gy0) / cell), 0, ny - 1); };
  // the entries the segments' boxes would take, before any allocation: over budget, no grid
  std::size_t entries = 0;
  for (std::size_t i = 0; i < seg_len_.size(); ++i) {
    const Vec2& a = pts_[i];
    const Vec2& b = pts_[i + 1];
    entries += static_cast<std::size_t>(ix(std::max(a.x, b.x)) - ix(std::min(a.x, b.x)) + 1) *
               static_cast<std::size_t>(iy(std::max(a.y, b.y)) - iy(std::min(a.y, b.y)) + 1);
  }
  if (entries > kMaxGridEntriesPerSegment * seg_len_.size() + 8192) return;
  cell_ = cell, nx_ = nx, ny_ = ny, gx0_ = gx0, gy0_ = gy0;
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

}  // namespace mojito::scoring
