// numpy's arithmetic where the scorer must reproduce its rounding exactly.
#pragma once

namespace mojito::scoring {

/// np.sum over a contiguous slice: numpy's pairwise sum (up to 128 values: 8 partial sums, then a fixed
/// tree; longer slices: both halves, split at a multiple of 8, summed that way and added).
inline double np_sum(const double* a, int n) {
  if (n > 128) {
    int half = n / 2;
    half -= half % 8;
    return np_sum(a, half) + np_sum(a + half, n - half);
  }
  if (n < 8) {
    double r = 0.0;
    for (int i = 0; i < n; ++i) r += a[i];
    return r;
  }
  double r[8];
  for (int j = 0; j < 8; ++j) r[j] = a[j];
  int i = 8;
  for (; i < n - (n % 8); i += 8)
    for (int j = 0; j < 8; ++j) r[j] += a[i + j];
  double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
  for (; i < n; ++i) res += a[i];
  return res;
}

}  // namespace mojito::scoring
