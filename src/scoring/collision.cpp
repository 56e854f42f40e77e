#include <cmath>
#include <vector>

#include "scoring/metrics.hpp"

namespace mojito::scoring {
namespace {
constexpr double kCollisionStopped = 5e-2;  // m/s: nuPlan's collision typing (stopped ego / track)
}  // namespace

StepMetric no_at_fault_collisions(const EgoTrajectory& ego, const Observations& obs) {
  const Scene& sc = *obs.scene;
  const int n = ego.size();
  StepMetric nc;
  std::vector<std::uint8_t> ignored(sc.track_type.size(), 0);
  for (int k = 0; k < n && nc.value > 0.0; ++k) {
    const EgoCoords& e = ego.coords[k];
    for (std::int64_t i = sc.step_box_start[k]; i < sc.step_box_start[k + 1]; ++i) {
      const int t = sc.box_track[i];
      if (obs.track_removed[t] || ignored[t]) continue;
      if (!intersects(e.data(), 4, ego.boxes[k], sc.box_corners[i].data(), 4, obs.box_aabb[i])) continue;
      const State& s = ego.states[k];
      bool at_fault;
      if (std::hypot(s[VX], s[VY]) <= kCollisionStopped) {
        at_fault = false;  // STOPPED_EGO
      } else if (!sc.track_is_agent[t] ||
                 std::hypot(sc.track_velocity[t].x, sc.track_velocity[t].y) <= kCollisionStopped) {
        at_fault = true;  // STOPPED_TRACK
      } else if (is_behind(s, ring_centroid(sc.box_corners[i].data(), 4))) {
        at_fault = false;  // ACTIVE_REAR
      } else if (segment_intersects_polygon(e[0], e[3], sc.box_corners[i].data(), 4)) {
        at_fault = true;  // ACTIVE_FRONT
      } else {
        at_fault = ego.areas.multiple[k] || ego.areas.nondrivable[k];  // ACTIVE_LATERAL
      }
      if (at_fault) {
        const double v = object_type::is_agent(sc.track_type[t]) ? 0.0 : 0.5;
        if (v < nc.value) nc.value = v;
        if (nc.first_step < 0) nc.first_step = k;
      } else {
        ignored[t] = 1;
      }
    }
  }
  return nc;
}

}  // namespace mojito::scoring
