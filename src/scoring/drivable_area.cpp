#include "scoring/metrics.hpp"

namespace mojito::scoring {

double drivable_area_compliance(const EgoTrajectory& ego) {
  for (int k = 0; k < ego.size(); ++k)
    if (ego.areas.nondrivable[k]) return 0.0;
  return 1.0;
}

}  // namespace mojito::scoring
