#include "scoring/ego.hpp"

#include <cmath>

namespace mojito::scoring {
namespace {
constexpr double kPi = 3.14159265358979311600;
}  // namespace

EgoCoords ego_coords(const State& s) {
  const double c = std::cos(s[HEADING]), sn = std::sin(s[HEADING]);
  const double d = Vehicle::rear_axle_to_center();
  const Vec2 ctr{s[X] + d * c, s[Y] + d * sn};
  const double hl = Vehicle::half_length(), hw = Vehicle::half_width();
  auto at = [&](double lon, double lat) { return Vec2{ctr.x + lon * c - lat * sn, ctr.y + lon * sn + lat * c}; };
  return {at(hl, hw), at(-hl, hw), at(-hl, -hw), at(hl, -hw), ctr};
}

void ego_footprints(const Trajectory& states, EgoCoords* coords, AABB* boxes) {
  for (std::size_t k = 0; k < states.size(); ++k) {
    coords[k] = ego_coords(states[k]);
    boxes[k] = box_of(coords[k].data(), 4);
  }
}

double relative_angle_deg(const State& ego, const Vec2& agent) {
  const double dx = agent.x - ego[X], dy = agent.y - ego[Y];
  const double norm = std::sqrt(dx * dx + dy * dy);
  const double dot = std::cos(ego[HEADING]) * (dx / norm) + std::sin(ego[HEADING]) * (dy / norm);
  return std::fabs(std::acos(dot) * (180.0 / kPi));
}

}  // namespace mojito::scoring
