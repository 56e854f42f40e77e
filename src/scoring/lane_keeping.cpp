#include "scoring/metrics.hpp"

namespace mojito::scoring {
namespace {
constexpr double kLaneDeviation = 0.5;  // m from the centreline
constexpr int kLaneSteps = 20;          // ceil(2.0 / 0.1) consecutive steps
}  // namespace

double lane_keeping(const EgoTrajectory& ego, const Polyline& centerline) {
  int run = 0;
  for (int k = 0; k < ego.size(); ++k) {
    if (ego.areas.centre_in_inter[k]) continue;
    run = centerline.distance(ego.coords[k][kCentre]) > kLaneDeviation ? run + 1 : 0;
    if (run >= kLaneSteps) return 0.0;
  }
  return 1.0;
}

}  // namespace mojito::scoring
