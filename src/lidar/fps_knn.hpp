// Uni3D's point grouping (docs/pillar_group.md §8): farthest point sampling of group centres over the whole
// cloud, then each centre's group_size nearest points as offsets from the centre.
#pragma once

#include <cstdint>
#include <optional>
#include <vector>

#include "lidar/cloud.hpp"
#include "lidar/tokens.hpp"

namespace mojito::lidar {

/// The largest |x|, |y|, |z| of a valid row: squared distances (up to 12 x bound^2) stay finite in float32.
inline constexpr double kMaxFpsCoordinate = 1e18;

struct FpsKnnOptions {
  int num_groups = 512;  // G
  int group_size = 64;   // S
  /// Throws std::invalid_argument unless G, S >= 1 and G * S * 3 <= kMaxTokenValues.
  void check() const;
};

/// Farthest point sampling over n points (x, y, z arrays): `count` indices, starting at `first`; each next
/// index maximises the distance to those already chosen (ties: lowest index). Uses an incremental
/// min-distance array: O(n * count).
std::vector<std::uint32_t> farthest_point_sample(const float* x, const float* y, const float* z, std::uint32_t n,
                                                 std::uint32_t count, std::uint32_t first);

/// Groups a cloud (rows with a non-finite x, y or z are ignored; a finite coordinate beyond
/// kMaxFpsCoordinate throws std::invalid_argument, as its distances would overflow) into `out` (G*S*3, G*3, G, G, G):
/// points = neighbour - centre, nearest first (ties by input index); centers = centre xyz; cells = the
/// centre's row in the input; counts = min(S, valid points); mask = true. With fewer valid points than S
/// the neighbours repeat cyclically; with fewer than G the remaining groups are padding (mask false,
/// cell -1, zeros). FPS starts at the first valid point (pointnet2's furthest_point_sample), or at a
/// seeded uniformly random valid point when `seed` is given.
void fps_knn_group(const CloudView& cloud, const FpsKnnOptions& options, std::optional<std::uint64_t> seed,
                   const TokensView& out);

}  // namespace mojito::lidar
