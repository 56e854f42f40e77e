#include <algorithm>
#include <limits>
#include <vector>

#include "scoring/metrics.hpp"
#include "scoring/numeric.hpp"

namespace mojito::scoring {
namespace {
constexpr double kCompliance = 2.0, kViolation = 6.0;  // m of off-route progress per window
constexpr int kHorizon = 10;                           // int(1.0 / 0.1) steps per window
}  // namespace

double driving_direction_compliance(const EgoTrajectory& ego, Version version) {
  const int n = ego.size();
  std::vector<double> prog(n, 0.0);
  for (int k = 1; k < n; ++k) {
    if (!ego.areas.oncoming[k]) continue;
    if (version == Version::V2 && ego.areas.centre_in_inter[k]) continue;
    prog[k] = dist(ego.coords[k][kCentre], ego.coords[k - 1][kCentre]);  // np.linalg.norm: sqrt of the sum of squares
  }
  double worst = -std::numeric_limits<double>::infinity();
  for (int k = 0; k < n; ++k) {
    const int lo = std::max(0, k - kHorizon);
    worst = std::max(worst, np_sum(prog.data() + lo, k + 1 - lo));
  }
  return worst < kCompliance ? 1.0 : (worst < kViolation ? 0.5 : 0.0);
}

}  // namespace mojito::scoring
