// The KKT system [[M, -Abar^T], [Abar, 0]] [x; lambda] = [f; g] of the constrained dynamics,
// solved through the Schur complement: M = L L^T (Cholesky, M is symmetric positive definite),
// Y = L^{-1} Abar^T, S = Y^T Y = Abar M^{-1} Abar^T = Ls Ls^T; then
//   lambda = S^{-1} (g - Y^T L^{-1} f),  x = L^{-T} (L^{-1} f + Y lambda).
// Equal to the LU solve of projections.py's KKTStep up to round-off; written as plain loops for
// the small sizes here (n <= ~20, c = l + k <= ~6), where Eigen's dynamic-size LU and products
// cost several times the arithmetic. The workspace is sized by resize(); factor() and solve()
// do not allocate.
#pragma once

#include <cmath>
#include <utility>

#include <Eigen/Core>

namespace mobman {

// Small dense kernels on column-major arrays (leading dimension n).
namespace dense {

// The kernels are templates on the size (N > 0: known at compile time, the loops unrolled;
// N = 0: the runtime size n); the functions below dispatch n <= 20 to the fixed sizes.

// In-place Cholesky a = L L^T of the column-major (n, n) a (lower triangle read and written,
// right-looking); the diagonal then holds 1 / L_jj (the solves multiply instead of divide).
// False when not positive definite.
template <int N>
inline bool cholesky_t(double* __restrict a, Eigen::Index n_) {
  const Eigen::Index n = N > 0 ? N : n_;
  for (Eigen::Index j = 0; j < n; ++j) {
    double* cj = a + j * n;
    const double d = cj[j];
    if (!(d > 0.0)) return false;
    const double inv = 1.0 / std::sqrt(d);
    cj[j] = inv;
    for (Eigen::Index i = j + 1; i < n; ++i) cj[i] *= inv;
    for (Eigen::Index k = j + 1; k < n; ++k) {
      const double f = cj[k];
      double* ck = a + k * n;
      for (Eigen::Index i = k; i < n; ++i) ck[i] -= cj[i] * f;
    }
  }
  return true;
}
// L z = z in place (L from cholesky(): lower, column-major, inverted diagonal)
template <int N>
inline void forward_t(const double* __restrict L, Eigen::Index n_, double* __restrict z) {
  const Eigen::Index n = N > 0 ? N : n_;
  for (Eigen::Index j = 0; j < n; ++j) {
    const double* cj = L + j * n;
    const double zj = z[j] * cj[j];
    z[j] = zj;
    for (Eigen::Index i = j + 1; i < n; ++i) z[i] -= cj[i] * zj;
  }
}
// L^T z = z in place
template <int N>
inline void backward_t(const double* __restrict L, Eigen::Index n_, double* __restrict z) {
  const Eigen::Index n = N > 0 ? N : n_;
  for (Eigen::Index j = n - 1; j >= 0; --j) {
    const double* cj = L + j * n;
    double s = z[j];
    for (Eigen::Index i = j + 1; i < n; ++i) s -= cj[i] * z[i];
    z[j] = s * cj[j];
  }
}

#define MOBMAN_DENSE_DISPATCH(fn, n, ...)                                                       \
  switch (n) {                                                                                \
    case 1: return fn<1>(__VA_ARGS__); case 2: return fn<2>(__VA_ARGS__);                     \
    case 3: return fn<3>(__VA_ARGS__); case 4: return fn<4>(__VA_ARGS__);                     \
    case 5: return fn<5>(__VA_ARGS__); case 6: return fn<6>(__VA_ARGS__);                     \
    case 7: return fn<7>(__VA_ARGS__); case 8: return fn<8>(__VA_ARGS__);                     \
    case 9: return fn<9>(__VA_ARGS__); case 10: return fn<10>(__VA_ARGS__);                   \
    case 11: return fn<11>(__VA_ARGS__); case 12: return fn<12>(__VA_ARGS__);                 \
    case 13: return fn<13>(__VA_ARGS__); case 14: return fn<14>(__VA_ARGS__);                 \
    case 15: return fn<15>(__VA_ARGS__); case 16: return fn<16>(__VA_ARGS__);                 \
    case 17: return fn<17>(__VA_ARGS__); case 18: return fn<18>(__VA_ARGS__);                 \
    case 19: return fn<19>(__VA_ARGS__); case 20: return fn<20>(__VA_ARGS__);                 \
    default: return fn<0>(__VA_ARGS__);                                                       \
  }

inline bool cholesky(double* a, Eigen::Index n) { MOBMAN_DENSE_DISPATCH(cholesky_t, n, a, n) }
inline void forward(const double* L, Eigen::Index n, double* z) {
  MOBMAN_DENSE_DISPATCH(forward_t, n, L, n, z)
}
inline void backward(const double* L, Eigen::Index n, double* z) {
  MOBMAN_DENSE_DISPATCH(backward_t, n, L, n, z)
}

// solve (L L^T) x = x in place
inline void chol_solve(const double* L, Eigen::Index n, double* x) {
  forward(L, n, x);
  backward(L, n, x);
}

// In-place LU with partial pivoting (LAPACK getrf's algorithm) of the column-major (n, n) a:
// piv[j] is the row swapped with row j at step j. Returns |det| = |prod U_jj| (0 for an exactly
// singular matrix, whose solve must not be used).
inline double lu(double* a, Eigen::Index n, int* piv) {
  double det = 1.0;
  for (Eigen::Index j = 0; j < n; ++j) {
    double* cj = a + j * n;
    Eigen::Index p = j;
    double best = std::abs(cj[j]);
    for (Eigen::Index i = j + 1; i < n; ++i)
      if (std::abs(cj[i]) > best) {
        best = std::abs(cj[i]);
        p = i;
      }
    piv[j] = static_cast<int>(p);
    if (p != j)
      for (Eigen::Index c = 0; c < n; ++c) std::swap(a[j + c * n], a[p + c * n]);
    const double d = cj[j];
    det *= std::abs(d);
    if (d == 0.0) continue;
    const double inv = 1.0 / d;
    for (Eigen::Index i = j + 1; i < n; ++i) cj[i] *= inv;
    for (Eigen::Index c = j + 1; c < n; ++c) {
      double* cc = a + c * n;
      const double f = cc[j];
      for (Eigen::Index i = j + 1; i < n; ++i) cc[i] -= cj[i] * f;
    }
  }
  return det;
}
// x = A^{-1} x with the factors of lu()
inline void lu_solve(const double* __restrict a, Eigen::Index n, const int* piv,
                     double* __restrict x) {
  for (Eigen::Index j = 0; j < n; ++j)
    if (piv[j] != j) std::swap(x[j], x[piv[j]]);
  for (Eigen::Index j = 0; j < n; ++j) {  // L (unit diagonal)
    const double* cj = a + j * n;
    const double xj = x[j];
    for (Eigen::Index i = j + 1; i < n; ++i) x[i] -= cj[i] * xj;
  }
  for (Eigen::Index j = n - 1; j >= 0; --j) {  // U
    const double* cj = a + j * n;
    x[j] /= cj[j];
    const double xj = x[j];
    for (Eigen::Index i = 0; i < j; ++i) x[i] -= cj[i] * xj;
  }
}

}  // namespace dense

class KKTSolver {
 public:
  void resize(Eigen::Index n, Eigen::Index c) {
    n_ = n;
    c_ = c;
    L_.setZero(n, n);
    Y_.setZero(n, c);
    S_.setZero(c, c);
    z_.setZero(n);
    r_.setZero(c);
  }

  // Factor with M (n, n) symmetric (both triangles) and the constraint rows A (l, n) and J
  // (k, n) (Abar = [A; J]). Returns false when M or S is not positive definite (a singular KKT
  // matrix: dependent constraints or a singular M).
  bool factor(const Eigen::MatrixXd& M, const Eigen::MatrixXd& A, const Eigen::MatrixXd& J) {
    const Eigen::Index n = n_, c = c_, l = A.rows(), k = J.rows();
    double* __restrict L = L_.data();
    const double* m = M.data();
    for (Eigen::Index i = 0; i < n * n; ++i) L[i] = m[i];
    if (!dense::cholesky(L, n)) return false;
    // Y = L^{-1} Abar^T, column by column
    double* __restrict Y = Y_.data();
    for (Eigen::Index i = 0; i < n; ++i) {
      for (Eigen::Index j = 0; j < l; ++j) Y[i + j * n] = A(j, i);
      for (Eigen::Index j = 0; j < k; ++j) Y[i + (l + j) * n] = J(j, i);
    }
    for (Eigen::Index j = 0; j < c; ++j) dense::forward(L, n, Y + j * n);
    double* __restrict S = S_.data();
    for (Eigen::Index j = 0; j < c; ++j)
      for (Eigen::Index i = j; i < c; ++i) {
        const double* yi = Y + i * n;
        const double* yj = Y + j * n;
        double s = 0.0;
        for (Eigen::Index t = 0; t < n; ++t) s += yi[t] * yj[t];
        S[i + j * c] = s;
        S[j + i * c] = s;
      }
    return dense::cholesky(S, c);
  }

  // x (n), lam (c) from f (n) and g (c); f == nullptr or g == nullptr: zero. x may alias f.
  void solve(const double* f, const double* g, double* x, double* lam) {
    const Eigen::Index n = n_, c = c_;
    double* z = z_.data();
    if (f) {
      for (Eigen::Index i = 0; i < n; ++i) z[i] = f[i];
      dense::forward(L_.data(), n, z);
    } else {
      for (Eigen::Index i = 0; i < n; ++i) z[i] = 0.0;
    }
    double* r = r_.data();
    for (Eigen::Index j = 0; j < c; ++j) {
      const double* y = Y_.data() + j * n;
      double s = 0.0;
      if (f)
        for (Eigen::Index t = 0; t < n; ++t) s += y[t] * z[t];
      r[j] = (g ? g[j] : 0.0) - s;
    }
    dense::forward(S_.data(), c, r);
    dense::backward(S_.data(), c, r);  // r = lambda
    for (Eigen::Index j = 0; j < c; ++j) {
      const double* y = Y_.data() + j * n;
      const double lj = r[j];
      for (Eigen::Index t = 0; t < n; ++t) z[t] += y[t] * lj;
    }
    dense::backward(L_.data(), n, z);
    for (Eigen::Index i = 0; i < n; ++i) x[i] = z[i];
    if (lam)
      for (Eigen::Index j = 0; j < c; ++j) lam[j] = r[j];
  }

 private:
  Eigen::Index n_ = 0, c_ = 0;
  Eigen::MatrixXd L_, Y_, S_;
  Eigen::VectorXd z_, r_;
};

}  // namespace mobman
