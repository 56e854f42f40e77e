#include "lidar/fps_knn.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <string>

#include "common/format.hpp"
#include "common/random.hpp"
#include "lidar/kdtree.hpp"

namespace mojito::lidar {

void FpsKnnOptions::check() const {
  if (num_groups < 1) throw std::invalid_argument("num_groups must be >= 1, got " + std::to_string(num_groups));
  if (group_size < 1) throw std::invalid_argument("group_size must be >= 1, got " + std::to_string(group_size));
  if (std::uint64_t(num_groups) * std::uint64_t(group_size) * 3 > kMaxTokenValues)
    throw std::invalid_argument("num_groups x group_size x 3 = " + std::to_string(num_groups) + " x " +
                                std::to_string(group_size) + " x 3 values, more than the 2^27 (512 MiB of float32) " +
                                "one call may return");
}

namespace {

constexpr int kLanes = 16;
typedef float vfloat __attribute__((vector_size(64)));
typedef std::int32_t vint __attribute__((vector_size(64)));

// One FPS step over blocks of 16 points: min-distance update against centre c, then the arg-max of the
// updated array (lowest index on ties). Padding lanes hold min-distance -1 and are never chosen.
// Compiled for AVX-512, AVX2 and baseline x86-64; the loader picks the best one for the machine.
__attribute__((target_clones("avx512f", "avx2", "default"))) std::uint32_t fps_step(const float* x, const float* y,
                                                                         const float* z, float* mind,
                                                                         std::size_t blocks, float cx, float cy,
                                                                         float cz) {
  vfloat best = vfloat{} - 2.0f;
  vint best_i = vint{};
  vint lane;
  for (int l = 0; l < kLanes; ++l) lane[l] = l;
  for (std::size_t b = 0; b < blocks; ++b) {
    vfloat vx, vy, vz, vm;
    std::memcpy(&vx, x + b * kLanes, sizeof vx);
    std::memcpy(&vy, y + b * kLanes, sizeof vy);
    std::memcpy(&vz, z + b * kLanes, sizeof vz);
    std::memcpy(&vm, mind + b * kLanes, sizeof vm);
    const vfloat dx = vx - cx, dy = vy - cy, dz = vz - cz;
    const vfloat d = dx * dx + dy * dy + dz * dz;
    vm = d < vm ? d : vm;
    std::memcpy(mind + b * kLanes, &vm, sizeof vm);
    const vint better = vm > best;
    best = better ? vm : best;
    best_i = better ? lane : best_i;
    lane += kLanes;
  }
  float bv = -3.0f;
  std::int32_t bi = 0;
  for (int l = 0; l < kLanes; ++l)
    if (best[l] > bv || (best[l] == bv && best_i[l] < bi)) {
      bv = best[l];
      bi = best_i[l];
    }
  return static_cast<std::uint32_t>(bi);
}

template <class T>
void fps_knn_impl(const CloudMap<T>& P, const FpsKnnOptions& o, std::optional<std::uint64_t> seed,
                  const TokensView& out) {
  const int G = o.num_groups, S = o.group_size;
  // Valid rows, as float32 structure-of-arrays.
  std::vector<std::uint32_t> row;
  row.reserve(std::size_t(P.rows()));
  for (Index i = 0; i < P.rows(); ++i) {
    const double x = double(P(i, 0)), y = double(P(i, 1)), z = double(P(i, 2));
    if (!std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z)) continue;
    if (std::fabs(x) > kMaxFpsCoordinate || std::fabs(y) > kMaxFpsCoordinate || std::fabs(z) > kMaxFpsCoordinate)
      throw std::invalid_argument("fps_knn_group needs |x|, |y|, |z| <= 1e18 (squared distances in float32), row " +
                                  std::to_string(i) + " has (" + format_number(x) + ", " + format_number(y) + ", " +
                                  format_number(z) + ")");
    row.push_back(static_cast<std::uint32_t>(i));
  }
  const auto n = static_cast<std::uint32_t>(row.size());
  std::vector<float> x(n), y(n), z(n);
  for (std::uint32_t j = 0; j < n; ++j) {
    x[j] = float(P(row[j], 0));
    y[j] = float(P(row[j], 1));
    z[j] = float(P(row[j], 2));
  }
  const std::uint32_t groups = std::min<std::uint32_t>(std::uint32_t(G), n);
  std::uint32_t first = 0;
  if (seed && n > 0) first = static_cast<std::uint32_t>(SplitMix64(derive_seed(*seed, 0)).below(n));
  const std::vector<std::uint32_t> centres = farthest_point_sample(x.data(), y.data(), z.data(), n, groups, first);

  const KdTree3 tree(x.data(), y.data(), z.data(), n);
  const int k = static_cast<int>(std::min<std::uint32_t>(std::uint32_t(S), n));
  std::vector<std::uint32_t> nbr(std::size_t(std::max(k, 1)));
  std::vector<float> d2(std::size_t(std::max(k, 1)));
  for (std::uint32_t g = 0; g < groups; ++g) {
    const std::uint32_t c = centres[g];
    const float q[3] = {x[c], y[c], z[c]};
    tree.knn(q, k, nbr.data(), d2.data());
    const Index ci = row[c];
    const T cx = P(ci, 0), cy = P(ci, 1), cz = P(ci, 2);
    float* dst = out.points + std::size_t(g) * S * 3;
    for (int j = 0; j < S; ++j) {
      const Index i = row[nbr[std::size_t(j % k)]];
      *dst++ = float(P(i, 0) - cx);
      *dst++ = float(P(i, 1) - cy);
      *dst++ = float(P(i, 2) - cz);
    }
    out.centers[3 * std::size_t(g)] = float(cx);
    out.centers[3 * std::size_t(g) + 1] = float(cy);
    out.centers[3 * std::size_t(g) + 2] = float(cz);
    out.cells[g] = static_cast<std::int32_t>(std::min<Index>(ci, std::numeric_limits<std::int32_t>::max()));
    out.counts[g] = k;
    out.mask[g] = true;
  }
  for (int g = int(groups); g < G; ++g) {
    std::fill_n(out.points + std::size_t(g) * S * 3, std::size_t(S) * 3, 0.0f);
    std::fill_n(out.centers + 3 * std::size_t(g), 3, 0.0f);
    out.cells[g] = -1;
    out.counts[g] = 0;
    out.mask[g] = false;
  }
}

}  // namespace

std::vector<std::uint32_t> farthest_point_sample(const float* x, const float* y, const float* z, std::uint32_t n,
                                                 std::uint32_t count, std::uint32_t first) {
  std::vector<std::uint32_t> chosen;
  if (n == 0 || count == 0) return chosen;
  if (first >= n) throw std::invalid_argument("farthest_point_sample: first index out of range");
  count = std::min(count, n);
  chosen.reserve(count);
  // Padded copies so the kernel runs on whole blocks; padding lanes have min-distance -1.
  const std::size_t blocks = (std::size_t(n) + kLanes - 1) / kLanes, padded = blocks * kLanes;
  std::vector<float> px(padded, 0.0f), py(padded, 0.0f), pz(padded, 0.0f);
  std::vector<float> mind(padded, -1.0f);
  std::copy_n(x, n, px.begin());
  std::copy_n(y, n, py.begin());
  std::copy_n(z, n, pz.begin());
  std::fill_n(mind.begin(), n, std::numeric_limits<float>::infinity());
  std::uint32_t c = first;
  chosen.push_back(c);
  while (chosen.size() < count) {
    c = fps_step(px.data(), py.data(), pz.data(), mind.data(), blocks, px[c], py[c], pz[c]);
    chosen.push_back(c);
  }
  return chosen;
}

void fps_knn_group(const CloudView& cloud, const FpsKnnOptions& options, std::optional<std::uint64_t> seed,
                   const TokensView& out) {
  cloud.check();
  options.check();
  if (cloud.rows >= Index(std::numeric_limits<std::uint32_t>::max()))
    throw std::invalid_argument("clouds of 2^32 points or more are not supported");
  visit(cloud, [&](const auto& map) { fps_knn_impl(map, options, seed, out); });
}

}  // namespace mojito::lidar
