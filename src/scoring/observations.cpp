#include "scoring/observations.hpp"

#include "scoring/ego.hpp"

namespace mojito::scoring {

Observations::Observations(const Scene& sc, Version version) : scene(&sc) {
  const std::size_t nb = sc.box_track.size();
  box_aabb.resize(nb);
  for (std::size_t i = 0; i < nb; ++i) box_aabb[i] = box_of(sc.box_corners[i].data(), 4);
  track_removed.assign(sc.track_type.size(), 0);
  if (version == Version::V2) {
    // LogReplayTrafficAgents: drop every track whose t0 box intersects the initial ego footprint
    const EgoCoords ego = ego_coords(sc.ego);
    const AABB eb = box_of(ego.data(), 4);
    for (std::int64_t i = sc.step_box_start[0]; i < sc.step_box_start[1]; ++i)
      if (intersects(ego.data(), 4, eb, sc.box_corners[i].data(), 4, box_aabb[i])) track_removed[sc.box_track[i]] = 1;
  }
  red_lights.resize(sc.red_lights.size());
  for (std::size_t p = 0; p < red_lights.size(); ++p) red_lights[p] = sc.red_lights.view(p);
}

}  // namespace mojito::scoring
