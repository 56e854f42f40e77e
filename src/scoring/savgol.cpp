#include "scoring/savgol.hpp"

#include <Eigen/Dense>
#include <cmath>
#include <stdexcept>
#include <string>

namespace mojito::scoring {
namespace {

/// Coefficients c (size = offsets) such that sum_k c_k y_k is the deriv-th derivative, at `at`, of the
/// degree-p least-squares polynomial through (offsets_k, y_k). Centred and scaled for conditioning,
/// solved by Householder QR.
std::vector<double> fit_coefficients(const std::vector<double>& offsets, int polyorder, int deriv, double at) {
  const int w = static_cast<int>(offsets.size());
  const int m = polyorder + 1;
  double centre = 0.0;
  for (double z : offsets) centre += z;
  centre /= w;
  double scale = 0.0;
  for (double z : offsets) scale = std::max(scale, std::fabs(z - centre));
  if (scale == 0.0) scale = 1.0;
  Eigen::MatrixXd U(w, m);
  for (int k = 0; k < w; ++k) {
    const double u = (offsets[k] - centre) / scale;
    double p = 1.0;
    for (int j = 0; j < m; ++j, p *= u) U(k, j) = p;
  }
  // e_j = d^deriv/du^deriv u^j at u_at
  const double ua = (at - centre) / scale;
  Eigen::VectorXd e = Eigen::VectorXd::Zero(m);
  for (int j = deriv; j < m; ++j) {
    double falling = 1.0;
    for (int t = 0; t < deriv; ++t) falling *= static_cast<double>(j - t);
    e(j) = falling * std::pow(ua, j - deriv);
  }
  // c = pinv(U)^T e = Q R^{-T} e
  Eigen::HouseholderQR<Eigen::MatrixXd> qr(U);
  const Eigen::MatrixXd R = qr.matrixQR().topLeftCorner(m, m).triangularView<Eigen::Upper>();
  const Eigen::VectorXd z = R.transpose().triangularView<Eigen::Lower>().solve(e);
  Eigen::VectorXd padded = Eigen::VectorXd::Zero(w);
  padded.head(m) = z;
  const Eigen::VectorXd c = qr.householderQ() * padded;
  std::vector<double> out(w);
  const double s = std::pow(scale, deriv);
  for (int k = 0; k < w; ++k) out[k] = c(k) / s;
  return out;
}

}  // namespace

SavgolFilter::SavgolFilter(int window, int polyorder, int deriv, double delta)
    : window_(window), half_(window / 2), lead_(window - 1 - window / 2) {
  if (window < 1 || window > kMaxWindow || polyorder < 0 || polyorder >= window || polyorder > kMaxOrder ||
      deriv < 0 || deriv > kMaxOrder || !(delta > 0.0 && std::isfinite(delta)))
    throw std::invalid_argument("savgol: need window <= " + std::to_string(kMaxWindow) + ", 0 <= polyorder < window, " +
                                "polyorder and deriv <= " + std::to_string(kMaxOrder) + " and finite delta > 0 (window " +
                                std::to_string(window) + ", polyorder " + std::to_string(polyorder) + ")");
  const double dscale = std::pow(delta, deriv);
  std::vector<double> offsets(window);
  // interior: samples i-lead .. i-lead+w-1, evaluated at position pos = half (odd) or half - 0.5 (even)
  const double pos = (window % 2 == 0) ? half_ - 0.5 : static_cast<double>(half_);
  for (int k = 0; k < window; ++k) offsets[k] = k - pos;
  interior_ = fit_coefficients(offsets, polyorder, deriv, 0.0);
  for (double& c : interior_) c /= dscale;
  // edges: polynomial of the first / last window evaluated at each of their outer half samples
  for (int k = 0; k < window; ++k) offsets[k] = k;
  left_.resize(static_cast<std::size_t>(half_) * window);
  right_.resize(static_cast<std::size_t>(half_) * window);
  for (int t = 0; t < half_; ++t) {
    const auto l = fit_coefficients(offsets, polyorder, deriv, t);
    const auto r = fit_coefficients(offsets, polyorder, deriv, window - half_ + t);
    for (int k = 0; k < window; ++k) {
      left_[t * window + k] = l[k] / dscale;
      right_[t * window + k] = r[k] / dscale;
    }
  }
}

void SavgolFilter::apply(const double* x, double* y, int n) const {
  if (n < window_) throw std::invalid_argument("savgol: series shorter than the window");
  for (int i = half_; i < n - half_; ++i) {
    const double* s = x + (i - lead_);
    double acc = 0.0;
    for (int k = 0; k < window_; ++k) acc += interior_[k] * s[k];
    y[i] = acc;
  }
  const double* tail = x + (n - window_);
  for (int t = 0; t < half_; ++t) {
    double a = 0.0, b = 0.0;
    for (int k = 0; k < window_; ++k) {
      a += left_[t * window_ + k] * x[k];
      b += right_[t * window_ + k] * tail[k];
    }
    y[t] = a;
    y[n - half_ + t] = b;
  }
}

double round8(double x) { return std::nearbyint(x * 1e8) / 1e8; }

}  // namespace mojito::scoring
