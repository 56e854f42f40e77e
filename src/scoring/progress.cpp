#include <algorithm>

#include "scoring/metrics.hpp"

namespace mojito::scoring {

double progress_raw(const EgoTrajectory& ego, const Polyline& centerline) {
  const int n = ego.size();
  return std::max(0.0, centerline.project(ego.coords[n - 1][kCentre]) - centerline.project(ego.coords[0][kCentre]));
}

}  // namespace mojito::scoring
