#include "scoring/scene.hpp"

#include <algorithm>
#include <stdexcept>

#include "scoring/validation.hpp"

namespace mojito::scoring {

PolygonView PolygonSet::view(std::size_t p) const {
  PolygonView v;
  v.xy = xy.data();
  v.ring_start = ring_start.data();
  v.first_ring = poly_ring_start[p];
  v.end_ring = poly_ring_start[p + 1];
  const std::int64_t r = v.first_ring;
  v.box = box_of(xy.data() + ring_start[r], static_cast<std::size_t>(ring_start[r + 1] - ring_start[r]));
  return v;
}

std::vector<std::int64_t> step_offsets(const std::int32_t* step, std::size_t n, int num_steps, const char* name) {
  if (num_steps < 1 || num_steps > limits::kMaxSteps)
    throw std::invalid_argument("num_steps must be in [1, " + std::to_string(limits::kMaxSteps) + "], got " +
                                std::to_string(num_steps));
  std::vector<std::int64_t> start(static_cast<std::size_t>(num_steps) + 1, 0);
  for (std::size_t i = 0; i < n; ++i) {
    if (step[i] < 0 || step[i] >= num_steps || (i > 0 && step[i] < step[i - 1]))
      throw std::invalid_argument(std::string(name) + " must be ascending within [0, num_steps): [" + std::to_string(i) +
                                  "] = " + std::to_string(step[i]));
    ++start[static_cast<std::size_t>(step[i]) + 1];
  }
  for (int k = 0; k < num_steps; ++k) start[k + 1] += start[k];
  return start;
}

std::vector<std::uint8_t> route_flags(const std::vector<std::int8_t>& layers, const std::vector<std::string>& ids,
                                      const std::vector<std::string>& route_lane_ids) {
  if (ids.size() != layers.size())
    throw std::invalid_argument("map_ids needs one entry per map polygon (" + std::to_string(layers.size()) + "), got " +
                                std::to_string(ids.size()));
  std::vector<const std::string*> route;
  route.reserve(route_lane_ids.size());
  for (const auto& id : route_lane_ids) route.push_back(&id);
  const auto less = [](const std::string* a, const std::string* b) { return *a < *b; };
  std::sort(route.begin(), route.end(), less);
  std::vector<std::uint8_t> on_route(layers.size());
  for (std::size_t p = 0; p < layers.size(); ++p)
    on_route[p] = layer::is_lane(layers[p]) && std::binary_search(route.begin(), route.end(), &ids[p], less);
  return on_route;
}

}  // namespace mojito::scoring
