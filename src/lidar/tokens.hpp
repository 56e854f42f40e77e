// Output of the LiDAR tokenisers (pillar_group, fps_knn_group): K tokens of N points with F features.
#pragma once

#include <cstdint>
#include <vector>

namespace mojito::lidar {

/// The most float32 point features (K x N x F, summed over a batch) one tokeniser call may write: 512 MiB.
/// Far above any real configuration (MOJITO's 512 x 64 x 3 is 98,304), and checked before anything is
/// allocated, so a mistyped size is a clear error instead of a multi-gigabyte allocation.
inline constexpr std::uint64_t kMaxTokenValues = std::uint64_t(1) << 27;

/// Caller-owned output buffers (C-contiguous): points K*N*F, centers K*3, cells K, counts K, mask K.
/// The tokenisers write every element, so the buffers need no initialisation.
struct TokensView {
  float* points = nullptr;
  float* centers = nullptr;
  std::int32_t* cells = nullptr;
  std::int32_t* counts = nullptr;
  bool* mask = nullptr;

  /// The view of item `b` of a batch laid out as [B][K]... with the given per-item sizes.
  TokensView item(std::size_t b, std::size_t K, std::size_t NF) const {
    return {points + b * K * NF, centers + b * K * 3, cells + b * K, counts + b * K, mask + b * K};
  }
};

/// Owning tokens, for C++ callers (benchmarks, tests); `view()` is what the tokenisers fill.
struct Tokens {
  int K = 0, N = 0, F = 0;
  std::vector<float> points, centers;
  std::vector<std::int32_t> cells, counts;
  std::vector<char> mask;  // not vector<bool>: we need addressable bytes

  Tokens(int K_, int N_, int F_)
      : K(K_), N(N_), F(F_), points(std::size_t(K_) * N_ * F_), centers(std::size_t(K_) * 3), cells(K_),
        counts(K_), mask(K_) {}
  TokensView view() {
    return {points.data(), centers.data(), cells.data(), counts.data(), reinterpret_cast<bool*>(mask.data())};
  }
};

}  // namespace mojito::lidar
