// Anderson acceleration of a fixed-point iteration x <- g(x) (Walker & Ni
// 2011, SIAM J. Numer. Anal. 49, 1715, "Anderson acceleration for fixed-point
// iterations", Algorithm AA with mixing 1): from the last m differences of
// the iterates and of their residuals f = g(x) - x, the next iterate is
//   x+ = x + f - (dX + dF) gamma,  gamma = argmin |f - dF gamma|_w,
// in a weighted norm. For a linear g it is equivalent to GMRES on the
// residual, so a slowly contracting iteration (the Stokes solve's Uzawa
// update of the pressure, physics/stokes.hpp) converges in far fewer steps.
#pragma once

#include <Eigen/Dense>
#include <cstddef>
#include <deque>
#include <vector>

#include "glacier/core/types.hpp"

namespace glacier {

class AndersonMixer {
 public:
  /// Depth m (0: the plain iteration x+ = g(x)).
  explicit AndersonMixer(int depth = 5) : depth_(depth) {}

  void reset() {
    dx_.clear();
    df_.clear();
    have_last_ = false;
  }

  /// Given x and g = g(x) (both of the same length as w, the weights of the
  /// norm), writes the next iterate into x.
  void update(std::vector<real>& x, const std::vector<real>& g, const std::vector<real>& w) {
    const std::size_t n = x.size();
    f_.resize(n);
    for (std::size_t i = 0; i < n; ++i) f_[i] = g[i] - x[i];
    if (have_last_ && depth_ > 0) {
      std::vector<real> dx(n), df(n);
      for (std::size_t i = 0; i < n; ++i) {
        dx[i] = x[i] - x_last_[i];
        df[i] = f_[i] - f_last_[i];
      }
      dx_.push_back(std::move(dx));
      df_.push_back(std::move(df));
      if (static_cast<int>(dx_.size()) > depth_) {
        dx_.pop_front();
        df_.pop_front();
      }
    }
    x_last_ = x;
    f_last_ = f_;
    have_last_ = true;
    const int m = static_cast<int>(df_.size());
    if (m == 0) {
      for (std::size_t i = 0; i < n; ++i) x[i] = g[i];
      return;
    }
    // Normal equations of the weighted least-squares problem, regularized
    // at the level of rounding so that nearly dependent columns do not blow up.
    Eigen::MatrixXd M(m, m);
    Eigen::VectorXd rhs(m);
    for (int a = 0; a < m; ++a) {
      real r = 0;
      for (std::size_t i = 0; i < n; ++i) r += w[i] * df_[a][i] * f_[i];
      rhs(a) = r;
      for (int b = a; b < m; ++b) {
        real s = 0;
        for (std::size_t i = 0; i < n; ++i) s += w[i] * df_[a][i] * df_[b][i];
        M(a, b) = M(b, a) = s;
      }
    }
    M.diagonal() *= 1 + 1e-10;
    const Eigen::VectorXd gamma = M.ldlt().solve(rhs);
    for (std::size_t i = 0; i < n; ++i) {
      real corr = 0;
      for (int a = 0; a < m; ++a) corr += gamma(a) * (dx_[a][i] + df_[a][i]);
      x[i] = x[i] + f_[i] - corr;
    }
  }

  std::size_t bytes() const {
    std::size_t b = (x_last_.capacity() + f_last_.capacity() + f_.capacity()) * sizeof(real);
    for (const auto& v : dx_) b += v.capacity() * sizeof(real);
    for (const auto& v : df_) b += v.capacity() * sizeof(real);
    return b;
  }

 private:
  int depth_;
  std::deque<std::vector<real>> dx_, df_;
  std::vector<real> x_last_, f_last_, f_;
  bool have_last_ = false;
};

}  // namespace glacier
