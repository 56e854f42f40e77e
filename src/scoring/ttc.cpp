#include <array>
#include <cmath>
#include <vector>

#include "scoring/metrics.hpp"

namespace mojito::scoring {
namespace {
constexpr double kStoppedSpeed = 5e-3;       // m/s: a slower ego cannot cause a TTC violation
constexpr int kOffsets[4] = {0, 3, 6, 9};    // steps ahead (0, 0.3, 0.6, 0.9 s)
}  // namespace

StepMetric time_to_collision(const EgoTrajectory& ego, const Observations& obs, const MapIndex& map, Version version) {
  const Scene& sc = *obs.scene;
  const int n = ego.size();
  StepMetric ttc;
  const int last_k = version == Version::V1 ? n - 1 : n - 1 - kOffsets[3];
  std::vector<std::uint8_t> ignored(sc.track_type.size(), 0);
  for (int k = 0; k <= last_k && ttc.value > 0.0; ++k) {
    const State& s = ego.states[k];
    const double speed = std::hypot(s[VX], s[VY]);
    if (speed < kStoppedSpeed) continue;
    const double dxs = std::cos(s[HEADING]) * speed, dys = std::sin(s[HEADING]) * speed;
    const bool lanes_or_off = ego.areas.multiple[k] || ego.areas.nondrivable[k];
    int in_inter = -1;  // lazily evaluated
    for (int off : kOffsets) {
      const int step = k + off;
      if (step >= sc.num_steps) continue;
      const double delta_t = static_cast<double>(off) * 0.1;
      std::array<Vec2, 4> poly;
      for (int c = 0; c < 4; ++c) poly[c] = {ego.coords[k][c].x + dxs * delta_t, ego.coords[k][c].y + dys * delta_t};
      const AABB pb = box_of(poly.data(), 4);
      for (std::int64_t i = sc.step_box_start[step]; i < sc.step_box_start[step + 1] && ttc.value > 0.0; ++i) {
        const int t = sc.box_track[i];
        if (obs.track_removed[t] || ignored[t]) continue;
        if (!intersects(poly.data(), 4, pb, sc.box_corners[i].data(), 4, obs.box_aabb[i])) continue;
        // the box's centroid, only for the few boxes that meet the ego (not kept for every box)
        const Vec2 centroid = ring_centroid(sc.box_corners[i].data(), 4);
        bool violation = is_ahead(s, centroid);
        if (!violation) {
          if (in_inter < 0) in_inter = map.in_intersection({s[X], s[Y]}) ? 1 : 0;
          violation = (lanes_or_off || in_inter == 1) && !is_behind(s, centroid);
        }
        if (violation) {
          ttc.value = 0.0;
          ttc.first_step = k;
        } else {
          ignored[t] = 1;
        }
      }
      if (ttc.value == 0.0) break;
    }
  }
  return ttc;
}

}  // namespace mojito::scoring
