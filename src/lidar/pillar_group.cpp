// PillarGroup's single-cloud and batched kernels with their option checks (about 490 lines: the two kernels
// share the binning, selection and sampling steps defined here, which read best next to each other).
#include "lidar/pillar_group.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <type_traits>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "common/format.hpp"
#include "common/parallel.hpp"
#include "common/random.hpp"

namespace mojito::lidar {

Feature Feature::parse(const std::string& name) {
  if (name == "x") return {x};
  if (name == "y") return {y};
  if (name == "z") return {z};
  if (name == "dx") return {dx};
  if (name == "dy") return {dy};
  if (name == "dz") return {dz};
  if (name.size() >= 2 && name[0] == 'c' &&
      std::all_of(name.begin() + 1, name.end(), [](char ch) { return ch >= '0' && ch <= '9'; }) &&
      name.size() <= 10) {
    return {column, std::stoi(name.substr(1))};
  }
  throw std::invalid_argument("unknown feature '" + name +
                              "': expected one of x, y, z, dx, dy, dz or c<k> (input column k, e.g. c3)");
}

PadMode parse_pad_mode(const std::string& name) {
  if (name == "empty_cells") return PadMode::empty_cells;
  if (name == "zeros") return PadMode::zeros;
  throw std::invalid_argument("unknown pad mode '" + name + "': expected 'empty_cells' or 'zeros'");
}

void PillarOptions::check() const {
  auto range = [](const char* axis, double lo, double hi, int n) {
    if (!std::isfinite(lo) || !std::isfinite(hi) || !(lo < hi))
      throw std::invalid_argument(std::string(axis) + "_range must be finite with lo < hi, got (" +
                                  format_number(lo) + ", " + format_number(hi) + ")");
    if (std::fabs(lo) > kMaxRangeBound || std::fabs(hi) > kMaxRangeBound)
      throw std::invalid_argument(std::string(axis) + "_range must lie within +-1e38 (so that every offset in it " +
                                  "is a finite float32), got (" + format_number(lo) + ", " + format_number(hi) + ")");
    if (n > 0 && !((hi - lo) / n >= kMinCellSize))
      throw std::invalid_argument(std::string(axis) + "_range is too narrow for its " + std::to_string(n) +
                                  " cells: a cell must be at least 1.2e-38 wide (FLT_MIN)");
  };
  if (nx < 1 || ny < 1 || std::int64_t(nx) * ny > kMaxGridCells)
    throw std::invalid_argument("grid must be two positive sizes with at most 2^24 cells, got (" +
                                std::to_string(nx) + ", " + std::to_string(ny) + ")");
  range("x", x_lo, x_hi, nx);
  range("y", y_lo, y_hi, ny);
  range("z", z_lo, z_hi, 0);
  if (num_pillars < 1) throw std::invalid_argument("num_pillars must be >= 1, got " + std::to_string(num_pillars));
  if (points_per_pillar < 1)
    throw std::invalid_argument("points_per_pillar must be >= 1, got " + std::to_string(points_per_pillar));
  if (pad == PadMode::empty_cells && std::int64_t(num_pillars) > std::int64_t(nx) * ny)
    throw std::invalid_argument("pad='empty_cells' needs num_pillars <= grid cells (" + std::to_string(nx * ny) +
                                "), got " + std::to_string(num_pillars) + "; use pad='zeros'");
  if (features.empty()) throw std::invalid_argument("features must name at least one feature");
  if (token_values() > kMaxTokenValues)
    throw std::invalid_argument("num_pillars x points_per_pillar x features = " + std::to_string(num_pillars) + " x " +
                                std::to_string(points_per_pillar) + " x " + std::to_string(features.size()) +
                                " values, more than the 2^27 (512 MiB of float32) one call may return");
}

void PillarOptions::check(Index cols) const {
  check();
  for (const Feature& f : features)
    if (f.kind == Feature::column && (f.column_index < 0 || f.column_index >= cols))
      throw std::invalid_argument("feature c" + std::to_string(f.column_index) + " needs an input column " +
                                  std::to_string(f.column_index) + ", but points have " + std::to_string(cols) +
                                  " columns");
}

namespace {

// The cell size along one axis, and whether dividing by it equals multiplying by its inverse exactly
// (a power of two), which lets the hot loop avoid a division per coordinate.
template <class T>
struct Axis {
  T lo, hi, size, inv;
  double lo_exact, size_exact;
  bool exact_inverse;
  int n;
  Axis(double lo_, double hi_, int n_)
      : lo(T(lo_)), hi(T(hi_)), size(T((hi_ - lo_) / n_)), inv(T(1) / size), lo_exact(lo_),
        size_exact((hi_ - lo_) / n_), n(n_) {
    int e = 0;
    exact_inverse = std::frexp(double(size), &e) == 0.5 && std::isfinite(double(inv));
  }
  // The reported (float32) centre of cell i; offsets are taken from this value.
  float center(int i) const { return float(lo_exact + (i + 0.5) * size_exact); }
};

// The in-range points, compacted in cloud order: their row in the input and their cell.
struct InRange {
  std::vector<std::uint32_t> row;
  std::vector<std::int32_t> cell;
  void reserve(std::size_t n) { row.reserve(n), cell.reserve(n); }
  void append(const std::uint32_t* r, const std::int32_t* c, std::size_t n) {
    row.insert(row.end(), r, r + n);
    cell.insert(cell.end(), c, c + n);
  }
};

#if defined(__SSE2__)
// x, y, z of four consecutive rows as three vectors. Rows of 3 or 4 floats (x y z, x y z intensity) are read
// as whole vectors and transposed; other strides element by element.
inline void load_xyz4(const float* p, Index rs, __m128& x, __m128& y, __m128& z) {
  if (rs == 4) {
    __m128 r0 = _mm_loadu_ps(p), r1 = _mm_loadu_ps(p + 4), r2 = _mm_loadu_ps(p + 8), r3 = _mm_loadu_ps(p + 12);
    _MM_TRANSPOSE4_PS(r0, r1, r2, r3);
    x = r0, y = r1, z = r2;
  } else if (rs == 3) {  // x0 y0 z0 x1 | y1 z1 x2 y2 | z2 x3 y3 z3
    const __m128 a = _mm_loadu_ps(p), b = _mm_loadu_ps(p + 4), c = _mm_loadu_ps(p + 8);
    const __m128 x2y2x3y3 = _mm_shuffle_ps(b, c, _MM_SHUFFLE(2, 1, 3, 2));  // x2 y2 x3 y3
    const __m128 y0z0y1z1 = _mm_shuffle_ps(a, b, _MM_SHUFFLE(1, 0, 2, 1));  // y0 z0 y1 z1
    const __m128 x0x1 = _mm_shuffle_ps(a, a, _MM_SHUFFLE(3, 0, 3, 0));      // x0 x1 x0 x1
    x = _mm_shuffle_ps(x0x1, x2y2x3y3, _MM_SHUFFLE(2, 0, 1, 0));            // x0 x1 x2 x3
    y = _mm_shuffle_ps(y0z0y1z1, x2y2x3y3, _MM_SHUFFLE(3, 1, 2, 0));        // y0 y1 y2 y3
    const __m128 z0z1 = y0z0y1z1;                                           // (z0 at 1, z1 at 3)
    const __m128 z2z3 = _mm_shuffle_ps(c, c, _MM_SHUFFLE(3, 0, 3, 0));      // z2 z3 z2 z3
    z = _mm_shuffle_ps(z0z1, z2z3, _MM_SHUFFLE(1, 0, 3, 1));                // z0 z1 z2 z3
  } else {
    x = _mm_setr_ps(p[0], p[rs], p[2 * rs], p[3 * rs]);
    y = _mm_setr_ps(p[1], p[rs + 1], p[2 * rs + 1], p[3 * rs + 1]);
    z = _mm_setr_ps(p[2], p[rs + 2], p[2 * rs + 2], p[3 * rs + 2]);
  }
}

// Pass 1 for the common case (float32 rows with unit column stride, power-of-two cell sizes), four points
// at a time with SSE2 (x86-64's baseline): the six range tests give a 4-bit mask, and only in-range points
// are emitted. Cells are computed in float (exact: integers below 2^24) to avoid SSE4.1's integer ops.
// Returns false (doing nothing) when the case does not apply.
bool pass1_sse2(const CloudMap<float>& P, const Axis<float>& ax, const Axis<float>& ay, float zlo, float zhi,
                std::vector<std::int32_t>& count, InRange& pts) {
  if (P.innerStride() != 1 || !ax.exact_inverse || !ay.exact_inverse || P.rows() == 0 ||
      std::int64_t(ax.n) * ay.n >= (std::int64_t(1) << 24))
    return false;
  const float* base = P.data();
  const Index rs = P.outerStride(), M = P.rows();
  const __m128 xlo = _mm_set1_ps(ax.lo), xhi = _mm_set1_ps(ax.hi), ylo = _mm_set1_ps(ay.lo),
               yhi = _mm_set1_ps(ay.hi), vzlo = _mm_set1_ps(zlo), vzhi = _mm_set1_ps(zhi);
  const __m128 xinv = _mm_set1_ps(ax.inv), yinv = _mm_set1_ps(ay.inv), nxf = _mm_set1_ps(float(ax.n));
  const __m128 xmax = _mm_set1_ps(float(ax.n - 1)), ymax = _mm_set1_ps(float(ay.n - 1));
  constexpr Index kBlock = 512;
  std::uint32_t b_row[kBlock + 4];
  std::int32_t b_cell[kBlock + 4];
  alignas(16) std::int32_t cell4[4];
  for (Index b0 = 0; b0 < M; b0 += kBlock) {
    const Index b1 = std::min(M, b0 + kBlock);
    int m = 0;
    Index i = b0;
    for (; i + 4 <= b1; i += 4) {
      __m128 x, y, z;
      load_xyz4(base + i * rs, rs, x, y, z);
      const __m128 in = _mm_and_ps(_mm_and_ps(_mm_and_ps(_mm_cmpge_ps(x, xlo), _mm_cmplt_ps(x, xhi)),
                                              _mm_and_ps(_mm_cmpge_ps(y, ylo), _mm_cmplt_ps(y, yhi))),
                                   _mm_and_ps(_mm_cmpge_ps(z, vzlo), _mm_cmplt_ps(z, vzhi)));
      const int bits = _mm_movemask_ps(in);
      const __m128 fx = _mm_and_ps(in, _mm_sub_ps(x, xlo)), fy = _mm_and_ps(in, _mm_sub_ps(y, ylo));
      const __m128 tx = _mm_min_ps(_mm_cvtepi32_ps(_mm_cvttps_epi32(_mm_mul_ps(fx, xinv))), xmax);
      const __m128 ty = _mm_min_ps(_mm_cvtepi32_ps(_mm_cvttps_epi32(_mm_mul_ps(fy, yinv))), ymax);
      _mm_store_si128(reinterpret_cast<__m128i*>(cell4), _mm_cvttps_epi32(_mm_add_ps(_mm_mul_ps(ty, nxf), tx)));
      for (int l = 0; l < 4; ++l) {  // branch-free left-pack: write every lane, advance on in-range ones
        b_row[m] = static_cast<std::uint32_t>(i + l);
        b_cell[m] = cell4[l];
        m += (bits >> l) & 1;
      }
    }
    for (; i < b1; ++i) {  // the block's tail, one point at a time
      const float* p = base + i * rs;
      const float x = p[0], y = p[1], z = p[2];
      if (!((x >= ax.lo) & (x < ax.hi) & (y >= ay.lo) & (y < ay.hi) & (z >= zlo) & (z < zhi))) continue;
      const int ix = std::min(static_cast<int>((x - ax.lo) * ax.inv), ax.n - 1);
      const int iy = std::min(static_cast<int>((y - ay.lo) * ay.inv), ay.n - 1);
      b_row[m] = static_cast<std::uint32_t>(i);
      b_cell[m] = iy * ax.n + ix;
      ++m;
    }
    for (int j = 0; j < m; ++j) ++count[std::size_t(b_cell[j])];
    pts.append(b_row, b_cell, std::size_t(m));
  }
  return true;
}
#endif

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define MOJITO_HAVE_AVX2_PASS1 1
// Left-pack table: for each 8-bit lane mask, the indices of its set lanes in order (then zeros).
struct LeftPack {
  std::int32_t idx[256][8];
  constexpr LeftPack() : idx() {
    for (int mask = 0; mask < 256; ++mask) {
      int k = 0;
      for (int l = 0; l < 8; ++l)
        if (mask >> l & 1) idx[mask][k++] = l;
    }
  }
};
constexpr LeftPack kLeftPack{};

// Pass 1 with AVX2, eight points at a time, for float32 rows (unit column stride, positive row stride) and
// power-of-two cell sizes: rows of 3 or 4 floats (x y z / x y z intensity) are loaded as vectors and
// de-interleaved by blends and permutes, other strides (NAVSIM's 6 columns) gathered; then the six range
// tests, the cells in integer arithmetic, and a table-driven left-pack of the in-range rows and cells.
__attribute__((target("avx2,popcnt"))) void pass1_avx2(const float* base, Index rs, Index M, const Axis<float>& ax,
                                                        const Axis<float>& ay, float zlo, float zhi,
                                                        std::vector<std::int32_t>& count, InRange& pts) {
  const __m256 xlo = _mm256_set1_ps(ax.lo), xhi = _mm256_set1_ps(ax.hi), ylo = _mm256_set1_ps(ay.lo),
               yhi = _mm256_set1_ps(ay.hi), vzlo = _mm256_set1_ps(zlo), vzhi = _mm256_set1_ps(zhi);
  const __m256 xinv = _mm256_set1_ps(ax.inv), yinv = _mm256_set1_ps(ay.inv);
  const __m256i nx = _mm256_set1_epi32(ax.n), xmax = _mm256_set1_epi32(ax.n - 1), ymax = _mm256_set1_epi32(ay.n - 1);
  const __m256i lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  // rows of 3: source lanes of x, y, z after the blends (see load below)
  const __m256i px = _mm256_setr_epi32(0, 3, 6, 1, 4, 7, 2, 5), py = _mm256_setr_epi32(1, 4, 7, 2, 5, 0, 3, 6),
                pz = _mm256_setr_epi32(2, 5, 0, 3, 6, 1, 4, 7);
  // rows of 4: the in-lane transpose leaves points in order 0 2 4 6 | 1 3 5 7
  const __m256i p4 = _mm256_setr_epi32(0, 4, 1, 5, 2, 6, 3, 7);
  const __m256i gather = _mm256_mullo_epi32(lanes, _mm256_set1_epi32(static_cast<std::int32_t>(rs)));
  constexpr Index kBlock = 512;
  alignas(32) std::uint32_t b_row[kBlock + 8];
  alignas(32) std::int32_t b_cell[kBlock + 8];
  for (Index b0 = 0; b0 < M; b0 += kBlock) {
    const Index b1 = std::min(M, b0 + kBlock);
    int m = 0;
    Index i = b0;
    for (; i + 8 <= b1; i += 8) {
      const float* p = base + i * rs;
      __m256 x, y, z;
      if (rs == 3) {  // a = x0 y0 z0 x1 y1 z1 x2 y2, b = z2 x3 y3 z3 x4 y4 z4 x5, c = y5 z5 x6 y6 z6 x7 y7 z7
        const __m256 a = _mm256_loadu_ps(p), b = _mm256_loadu_ps(p + 8), c = _mm256_loadu_ps(p + 16);
        x = _mm256_permutevar8x32_ps(_mm256_blend_ps(_mm256_blend_ps(a, b, 0x92), c, 0x24), px);
        y = _mm256_permutevar8x32_ps(_mm256_blend_ps(_mm256_blend_ps(a, b, 0x24), c, 0x49), py);
        z = _mm256_permutevar8x32_ps(_mm256_blend_ps(_mm256_blend_ps(a, b, 0x49), c, 0x92), pz);
      } else if (rs != 4) {  // any other row stride: three gathers
        x = _mm256_i32gather_ps(p, gather, 4);
        y = _mm256_i32gather_ps(p + 1, gather, 4);
        z = _mm256_i32gather_ps(p + 2, gather, 4);
      } else {
        const __m256 r0 = _mm256_loadu_ps(p), r1 = _mm256_loadu_ps(p + 8), r2 = _mm256_loadu_ps(p + 16),
                     r3 = _mm256_loadu_ps(p + 24);
        const __m256 t0 = _mm256_unpacklo_ps(r0, r1), t1 = _mm256_unpacklo_ps(r2, r3);
        const __m256 t2 = _mm256_unpackhi_ps(r0, r1), t3 = _mm256_unpackhi_ps(r2, r3);
        x = _mm256_permutevar8x32_ps(_mm256_shuffle_ps(t0, t1, _MM_SHUFFLE(1, 0, 1, 0)), p4);
        y = _mm256_permutevar8x32_ps(_mm256_shuffle_ps(t0, t1, _MM_SHUFFLE(3, 2, 3, 2)), p4);
        z = _mm256_permutevar8x32_ps(_mm256_shuffle_ps(t2, t3, _MM_SHUFFLE(1, 0, 1, 0)), p4);
      }
      const __m256 in = _mm256_and_ps(
          _mm256_and_ps(_mm256_and_ps(_mm256_cmp_ps(x, xlo, _CMP_GE_OQ), _mm256_cmp_ps(x, xhi, _CMP_LT_OQ)),
                        _mm256_and_ps(_mm256_cmp_ps(y, ylo, _CMP_GE_OQ), _mm256_cmp_ps(y, yhi, _CMP_LT_OQ))),
          _mm256_and_ps(_mm256_cmp_ps(z, vzlo, _CMP_GE_OQ), _mm256_cmp_ps(z, vzhi, _CMP_LT_OQ)));
      const int bits = _mm256_movemask_ps(in);
      const __m256 fx = _mm256_and_ps(in, _mm256_sub_ps(x, xlo)), fy = _mm256_and_ps(in, _mm256_sub_ps(y, ylo));
      const __m256i ix = _mm256_min_epi32(_mm256_cvttps_epi32(_mm256_mul_ps(fx, xinv)), xmax);
      const __m256i iy = _mm256_min_epi32(_mm256_cvttps_epi32(_mm256_mul_ps(fy, yinv)), ymax);
      const __m256i cell = _mm256_add_epi32(_mm256_mullo_epi32(iy, nx), ix);
      const __m256i rows = _mm256_add_epi32(_mm256_set1_epi32(static_cast<std::int32_t>(i)), lanes);
      const __m256i perm = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(kLeftPack.idx[bits]));
      _mm256_storeu_si256(reinterpret_cast<__m256i*>(b_row + m), _mm256_permutevar8x32_epi32(rows, perm));
      _mm256_storeu_si256(reinterpret_cast<__m256i*>(b_cell + m), _mm256_permutevar8x32_epi32(cell, perm));
      m += __builtin_popcount(static_cast<unsigned>(bits));
    }
    for (; i < b1; ++i) {  // the block's tail, one point at a time
      const float* p = base + i * rs;
      const float x = p[0], y = p[1], z = p[2];
      if (!((x >= ax.lo) & (x < ax.hi) & (y >= ay.lo) & (y < ay.hi) & (z >= zlo) & (z < zhi))) continue;
      const int cx = std::min(static_cast<int>((x - ax.lo) * ax.inv), ax.n - 1);
      const int cy = std::min(static_cast<int>((y - ay.lo) * ay.inv), ay.n - 1);
      b_row[m] = static_cast<std::uint32_t>(i);
      b_cell[m] = cy * ax.n + cx;
      ++m;
    }
    for (int j = 0; j < m; ++j) ++count[std::size_t(b_cell[j])];
    pts.append(b_row, b_cell, std::size_t(m));
  }
}
#endif

template <class T>
bool pass1_fast(const CloudMap<T>& P, const Axis<T>& ax, const Axis<T>& ay, T zlo, T zhi,
                std::vector<std::int32_t>& count, InRange& pts) {
#if defined(__SSE2__)
  if constexpr (std::is_same_v<T, float>) {
#if defined(MOJITO_HAVE_AVX2_PASS1)
    const bool rows = P.innerStride() == 1 && P.outerStride() >= 3 && P.outerStride() < (Index(1) << 27);
    if (rows && ax.exact_inverse && ay.exact_inverse && P.rows() < (Index(1) << 31) &&
        __builtin_cpu_supports("avx2")) {
      pass1_avx2(P.data(), P.outerStride(), P.rows(), ax, ay, zlo, zhi, count, pts);
      return true;
    }
#endif
    return pass1_sse2(P, ax, ay, zlo, zhi, count, pts);
  }
#endif
  (void)P, (void)ax, (void)ay, (void)zlo, (void)zhi, (void)count, (void)pts;
  return false;
}

template <class T>
void pillar_group_impl(const CloudMap<T>& P, const PillarOptions& o, std::uint64_t seed, const TokensView& out) {
  const Index M = P.rows();
  const int K = o.num_pillars, N = o.points_per_pillar, F = o.num_features();
  const int nx = o.nx, ncells = o.nx * o.ny;
  const Axis<T> ax(o.x_lo, o.x_hi, o.nx), ay(o.y_lo, o.y_hi, o.ny);
  const T zlo = T(o.z_lo), zhi = T(o.z_hi);

  // Pass 1: crop + binning, branch-free, in blocks. Every row is written to the block's list but only an
  // in-range one advances it (every comparison with NaN is false, so NaN rows never do); the in-range
  // (row, cell) pairs are appended to `pts` and counted. Counting only in-range rows matters: counting the
  // others in a spare bucket would chain them all through one memory location. The cell division is a
  // multiplication when the cell size is a power of two (exact then).
  std::vector<std::int32_t> count(std::size_t(ncells), 0);
  InRange pts;
  pts.reserve(std::size_t(M / 4 + 16));
  auto pass1 = [&](auto exact_inverse) {
    constexpr bool exact = decltype(exact_inverse)::value;
    constexpr Index kBlock = 512;
    std::uint32_t b_row[kBlock + 1];
    std::int32_t b_cell[kBlock + 1];
    const int nxm = ax.n - 1, nym = ay.n - 1;
    for (Index b0 = 0; b0 < M; b0 += kBlock) {
      const Index b1 = std::min(M, b0 + kBlock);
      int m = 0;
      for (Index i = b0; i < b1; ++i) {
        const T x = P(i, 0), y = P(i, 1), z = P(i, 2);
        const bool in = (x >= ax.lo) & (x < ax.hi) & (y >= ay.lo) & (y < ay.hi) & (z >= zlo) & (z < zhi);
        const T fx = in ? x - ax.lo : T(0), fy = in ? y - ay.lo : T(0);  // no float->int cast of garbage
        int ix = static_cast<int>(exact ? fx * ax.inv : fx / ax.size);
        int iy = static_cast<int>(exact ? fy * ay.inv : fy / ay.size);
        ix = ix < nxm ? ix : nxm;
        iy = iy < nym ? iy : nym;
        b_row[m] = static_cast<std::uint32_t>(i);
        b_cell[m] = iy * nx + ix;
        m += in;
      }
      for (int j = 0; j < m; ++j) ++count[std::size_t(b_cell[j])];
      pts.append(b_row, b_cell, std::size_t(m));
    }
  };
  if (!pass1_fast(P, ax, ay, zlo, zhi, count, pts)) {
    if (ax.exact_inverse && ay.exact_inverse) pass1(std::true_type{});
    else pass1(std::false_type{});
  }
  const Index m = Index(pts.row.size());

  // Selection: top-K by (count desc, cell asc), or every non-empty cell in cell order plus padding.
  std::vector<std::int32_t> chosen;  // real (non-empty) cells in token order
  std::vector<std::int32_t> empty;
  chosen.reserve(std::size_t(std::min(K, ncells)));
  for (std::int32_t c = 0; c < ncells; ++c) (count[std::size_t(c)] > 0 ? chosen : empty).push_back(c);
  if (static_cast<Index>(chosen.size()) >= K) {
    auto denser = [&](std::int32_t a, std::int32_t b) {  // a strict total order: the result is unique
      const std::int32_t ca = count[std::size_t(a)], cb = count[std::size_t(b)];
      return ca != cb ? ca > cb : a < b;
    };
    std::nth_element(chosen.begin(), chosen.begin() + (K - 1), chosen.end(), denser);
    std::sort(chosen.begin(), chosen.begin() + K, denser);
    chosen.resize(std::size_t(K));
  }
  const int R = static_cast<int>(chosen.size());
  SplitMix64 rng(derive_seed(seed, 0));

  // Padding tokens.
  for (int r = R; r < K; ++r) {
    out.counts[r] = 0;
    out.mask[r] = false;
    float* ctr = out.centers + std::size_t(r) * 3;
    if (o.pad == PadMode::empty_cells) {  // empty cells uniformly, with replacement (torch.randint)
      const std::int32_t c = empty[std::size_t(rng.below(empty.size()))];
      out.cells[r] = c;
      ctr[0] = ax.center(c % nx);
      ctr[1] = ay.center(c / nx);
    } else {
      out.cells[r] = -1;
      ctr[0] = ctr[1] = 0.0f;
    }
    ctr[2] = 0.0f;
  }
  std::fill(out.points + std::size_t(R) * N * F, out.points + std::size_t(K) * N * F, 0.0f);

  // Pass 2 (in-range points only, in cloud order): the chosen pillars' rows, grouped by rank. Rows of
  // unchosen cells go, branch-free, to a spare slot at the end (rank R, never advanced).
  std::vector<std::int32_t> rank(std::size_t(ncells), R);
  std::vector<Index> start(std::size_t(R) + 1, 0);
  for (int r = 0; r < R; ++r) {
    rank[std::size_t(chosen[std::size_t(r)])] = r;
    start[std::size_t(r) + 1] = start[std::size_t(r)] + count[std::size_t(chosen[std::size_t(r)])];
  }
  const auto total = static_cast<std::size_t>(start[std::size_t(R)]);
  std::vector<std::uint32_t> member_row(total + 1);
  std::vector<Index> fill(start.begin(), start.end());  // fill[R] = total: the spare slot
  for (Index j = 0; j < m; ++j) {
    const std::int32_t r = rank[std::size_t(pts.cell[std::size_t(j)])];
    member_row[std::size_t(fill[std::size_t(r)])] = pts.row[std::size_t(j)];
    fill[std::size_t(r)] += (r != R);
  }

  // Sampling and features, one chosen pillar at a time. A pillar of k < N points computes its k rows once
  // and repeats them cyclically.
  for (int r = 0; r < R; ++r) {
    const std::int32_t c = chosen[std::size_t(r)];
    const int ix = c % nx, iy = c / nx;
    const Index k = count[std::size_t(c)];
    std::uint32_t* seg = member_row.data() + start[std::size_t(r)];
    if (k >= N)  // partial Fisher-Yates: a uniform subset of N, in random order
      for (int j = 0; j < N; ++j)
        std::swap(seg[j], seg[std::size_t(j) + std::size_t(rng.below(std::uint64_t(k - j)))]);
    const float cxf = ax.center(ix), cyf = ay.center(iy);
    const T cx = T(cxf), cy = T(cyf);
    out.cells[r] = c;
    out.counts[r] = static_cast<std::int32_t>(std::min<Index>(k, std::numeric_limits<std::int32_t>::max()));
    out.mask[r] = true;
    out.centers[std::size_t(r) * 3 + 0] = cxf;
    out.centers[std::size_t(r) * 3 + 1] = cyf;
    out.centers[std::size_t(r) * 3 + 2] = 0.0f;
    float* dst = out.points + std::size_t(r) * N * F;
    const int distinct = int(std::min<Index>(k, N));
    for (int j = 0; j < distinct; ++j) {
      const Index q = seg[j];
      const T xyz[3] = {P(q, 0), P(q, 1), P(q, 2)};
      for (int f = 0; f < F; ++f) {
        const Feature& ft = o.features[std::size_t(f)];
        T v;
        switch (ft.kind) {
          case Feature::x: v = xyz[0]; break;
          case Feature::y: v = xyz[1]; break;
          case Feature::z: v = xyz[2]; break;
          case Feature::dx: v = xyz[0] - cx; break;
          case Feature::dy: v = xyz[1] - cy; break;
          case Feature::dz: v = xyz[2]; break;  // centre z is 0
          default: v = P(q, ft.column_index); break;
        }
        *dst++ = static_cast<float>(v);
      }
    }
    const float* first = out.points + std::size_t(r) * N * F;
    for (int j = distinct; j < N; ++j, dst += F) std::copy_n(first + std::size_t(j % distinct) * F, F, dst);
  }
}

}  // namespace

void pillar_group(const CloudView& cloud, const PillarOptions& options, std::uint64_t seed, const TokensView& out) {
  cloud.check();
  options.check(cloud.cols);
  if (cloud.rows >= Index(std::numeric_limits<std::uint32_t>::max()))
    throw std::invalid_argument("clouds of 2^32 points or more are not supported");
  visit(cloud, [&](const auto& map) { pillar_group_impl(map, options, seed, out); });
}

Tokens pillar_group(const CloudView& cloud, const PillarOptions& options, std::uint64_t seed) {
  Tokens t(options.num_pillars, options.points_per_pillar, options.num_features());
  pillar_group(cloud, options, seed, t.view());
  return t;
}

void check_batch(const std::vector<CloudView>& clouds, const PillarOptions& options,
                 const std::vector<std::uint64_t>& seeds) {
  if (seeds.size() != clouds.size())
    throw std::invalid_argument("need one seed per cloud: " + std::to_string(clouds.size()) + " clouds, " +
                                std::to_string(seeds.size()) + " seeds");
  options.check();
  for (const CloudView& c : clouds) {
    c.check();
    options.check(c.cols);
  }
  if (options.token_values() * clouds.size() > kMaxTokenValues)
    throw std::invalid_argument(std::to_string(clouds.size()) + " clouds of " + std::to_string(options.token_values()) +
                                " values each are more than the 2^27 (512 MiB of float32) one call may return");
}

void pillar_group_batch(const std::vector<CloudView>& clouds, const PillarOptions& options,
                        const std::vector<std::uint64_t>& seeds, int num_threads, const TokensView& out) {
  check_batch(clouds, options, seeds);  // fail before any work starts
  const std::size_t K = std::size_t(options.num_pillars);
  const std::size_t NF = std::size_t(options.points_per_pillar) * std::size_t(options.num_features());
  parallel_for(clouds.size(), num_threads,
               [&](std::size_t b) { pillar_group(clouds[b], options, seeds[b], out.item(b, K, NF)); });
}

}  // namespace mojito::lidar
