// The tracked objects and red lights of a scene as the collision, TTC and traffic-light metrics read them.
#pragma once

#include <cstdint>
#include <vector>

#include "scoring/geometry.hpp"
#include "scoring/scene.hpp"

namespace mojito::scoring {

/// Per-box and per-track facts that do not depend on the proposal. Lifetime: keeps a pointer to and views
/// into the (validated) scene, which must outlive it.
struct Observations {
  Observations() = default;
  Observations(const Scene& scene, Version version);

  const Scene* scene = nullptr;
  std::vector<AABB> box_aabb;                // box of each box's corners
  std::vector<std::uint8_t> track_removed;   // v2 log replay: tracks whose t0 box meets the initial ego box
  std::vector<PolygonView> red_lights;       // views of scene.red_lights
};

}  // namespace mojito::scoring
