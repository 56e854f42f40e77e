// Savitzky–Golay filtering with SciPy's `savgol_filter(mode="interp")` semantics (docs/navsim_scoring.md §5.6):
// interior samples use the least-squares polynomial of the window (even windows: samples i−w/2+1 … i+w/2,
// evaluated half a sample ahead, as SciPy's convolution places them); the first and last w/2 outputs use
// the polynomial fitted to the first / last w samples, evaluated at each sample ("interp" edges).
#pragma once

#include <cstddef>
#include <vector>

namespace mojito::scoring {

class SavgolFilter {
 public:
  /// The longest window: its edge tables hold window² coefficients (the scorer's longest is 241 samples).
  static constexpr int kMaxWindow = 1024;
  /// The highest polynomial order and derivative (the scorer's are 3 and 2); each edge sample costs one QR
  /// of a window x (polyorder + 1) matrix.
  static constexpr int kMaxOrder = 16;

  /// window: 1 .. kMaxWindow samples, 0 <= polyorder < window, polyorder and deriv <= kMaxOrder,
  /// deriv >= 0, finite delta > 0 (std::invalid_argument otherwise).
  SavgolFilter(int window, int polyorder, int deriv, double delta);

  /// y[i] = filtered x[i], i < n (n >= window). x and y must not alias.
  void apply(const double* x, double* y, int n) const;

  int window() const { return window_; }

 private:
  int window_, half_, lead_;
  std::vector<double> interior_;  // window coefficients
  std::vector<double> left_;      // half_ x window: outputs 0 .. half_-1 from samples 0 .. window-1
  std::vector<double> right_;     // half_ x window: outputs n-half_ .. n-1 from samples n-window .. n-1
};

/// numpy.round(x, 8): multiply, round half to even, divide.
double round8(double x);

}  // namespace mojito::scoring
