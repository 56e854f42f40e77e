// PillarGroup: MOJITO's LiDAR tokeniser (docs/pillar_group.md).
//
// One pass over the cloud crops and bins every point into an nx × ny grid of vertical pillars and counts
// them; the K most populated cells are chosen (count descending, ties by ascending cell index), or all
// non-empty cells in index order followed by padding; each chosen pillar gets N of its points (a uniform
// random subset without replacement when it has at least N, cyclic repeats in cloud order otherwise),
// turned into per-point features chosen by name.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "lidar/cloud.hpp"
#include "lidar/tokens.hpp"

namespace mojito::lidar {

/// One per-point feature: an absolute coordinate, an offset from the pillar centre, or an input column.
struct Feature {
  enum Kind { x, y, z, dx, dy, dz, column } kind = x;
  int column_index = 0;  // for Kind::column: the input column (c3 = intensity in NAVSIM's layout)

  /// "x", "y", "z", "dx", "dy", "dz" or "c<k>" (input column k); throws std::invalid_argument otherwise.
  static Feature parse(const std::string& name);
};

enum class PadMode { empty_cells, zeros };
PadMode parse_pad_mode(const std::string& name);

/// The largest |bound| of x_range, y_range and z_range: every in-range offset x - x_lo (and hi - lo itself)
/// is then a finite float32, so no cell index can overflow.
inline constexpr double kMaxRangeBound = 1e38;
/// The smallest cell size (hi - lo) / n: 1 / size stays a finite float32.
inline constexpr double kMinCellSize = 1.1754943508222875e-38;  // FLT_MIN
/// The most grid cells nx * ny (the per-call count and rank tables hold one int32 each).
inline constexpr std::int64_t kMaxGridCells = std::int64_t(1) << 24;

struct PillarOptions {
  double x_lo = 0.0, x_hi = 32.0;
  double y_lo = -16.0, y_hi = 16.0;
  double z_lo = -3.0, z_hi = 100.0;
  int nx = 32, ny = 32;
  int num_pillars = 512;        // K
  int points_per_pillar = 64;   // N
  std::vector<Feature> features = {{Feature::dx}, {Feature::dy}, {Feature::z}};
  PadMode pad = PadMode::empty_cells;

  /// Throws std::invalid_argument naming the bad option: ranges finite with lo < hi, |bounds| <=
  /// kMaxRangeBound and cells of at least kMinCellSize, 1 <= nx * ny <= kMaxGridCells, K, N >= 1 (K at most
  /// the grid's cells with pad 'empty_cells'), features non-empty and K * N * F <= kMaxTokenValues.
  void check() const;
  /// check(), and every c<k> feature names one of the cloud's `cols` columns.
  void check(Index cols) const;
  int num_features() const { return static_cast<int>(features.size()); }
  std::uint64_t token_values() const { return std::uint64_t(num_pillars) * points_per_pillar * features.size(); }
};

/// Tokenises one cloud into `out` (sized K*N*F, K*3, K, K, K). The same seed gives the same tokens.
/// Randomness is drawn in a fixed order: padding cells first, then each sampled pillar in rank order.
void pillar_group(const CloudView& cloud, const PillarOptions& options, std::uint64_t seed, const TokensView& out);

/// Convenience overload returning owning tokens.
Tokens pillar_group(const CloudView& cloud, const PillarOptions& options, std::uint64_t seed);

/// Everything pillar_group_batch checks before it starts: one seed per cloud, every cloud and the options
/// (also for an empty batch), and the whole batch's K * N * F * B <= kMaxTokenValues. Throws
/// std::invalid_argument; callers allocating the output call it first.
void check_batch(const std::vector<CloudView>& clouds, const PillarOptions& options,
                 const std::vector<std::uint64_t>& seeds);

/// Tokenises clouds[i] with seeds[i] into item i of `out` (batched layout [B][K]...), on up to
/// `num_threads` threads (<= 0: all cores). Each cloud's tokens equal pillar_group(clouds[i], seeds[i]),
/// whatever the thread count.
void pillar_group_batch(const std::vector<CloudView>& clouds, const PillarOptions& options,
                        const std::vector<std::uint64_t>& seeds, int num_threads, const TokensView& out);

}  // namespace mojito::lidar
