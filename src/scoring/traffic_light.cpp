#include "scoring/metrics.hpp"

namespace mojito::scoring {

double traffic_light_compliance(const EgoTrajectory& ego, const Observations& obs) {
  const Scene& sc = *obs.scene;
  for (int k = 0; k < ego.size(); ++k)
    for (std::int64_t i = sc.step_red_start[k]; i < sc.step_red_start[k + 1]; ++i)
      if (intersects(ego.coords[k].data(), 4, ego.boxes[k], obs.red_lights[i])) return 0.0;
  return 1.0;
}

}  // namespace mojito::scoring
