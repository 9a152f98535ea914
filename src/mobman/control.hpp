// The controller side of the compiled engine, mirroring operation by operation
// mobman_pin/control/current_loops.py (the drives' current loops and solve_robust_error),
// controllers/common.py (torques_for; L^{+T} u_a through L^T L), controllers/laws.py (the motion laws, force
// laws, CurrentDrive, DeltaSchedule) and controllers/hybrid.py (HybridController.update).
//
// Started from the lead's draft (notes/cpp/control.hpp), checked line by line against the
// Python; the changes: the laws read the products the nominal model's evaluate_control()
// computes (CG1 = Cbar zeta_dot + G1 instead of Cbar and G1, L^T CG1 instead of
// C_L zeta_dot + G_L), the spectral norms go through small symmetric eigenproblems, the
// operations keep the Python order, errors carry the Python messages.
//
// Workspace is sized in configure(); update(), CurrentLoop::voltage() and implicit_step() do
// not allocate (tests/test_engines.py counts malloc calls).
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <Eigen/SVD>

#include "mobman/constrained_model.hpp"
#include "mobman/kkt_solver.hpp"

namespace mobman {

// mobman_pin.exceptions.ActuationError
struct ActuationError : std::runtime_error {
  using std::runtime_error::runtime_error;
};
// mobman_pin.exceptions.CurrentLoopError (a divergence of the run, "current loop (...)")
struct CurrentLoopError : std::runtime_error {
  using std::runtime_error::runtime_error;
};
// mobman_pin.exceptions.ControllerError (check_command)
struct ControllerError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// ---------------------------------------------------------------------------------------------
// current loops (mobman_pin/control/current_loops.py)

enum class LoopKind { Voltage = 0, PI = 1, Robust = 2 };

// solve_robust_error: (D + phi(||e||)) e = b, phi(s) = sum_i mu_i^2 / (s mu_i + delta):
// safeguarded Newton on F(s) = ||b / (D + phi(s))|| - s over [0, ||b / D||], warm started from
// s_guess (< 0: none). Writes e (m) [A]; returns s = ||e|| [A]. den is workspace (m).
inline double solve_robust_error(const VectorXd& b, const VectorXd& D, const double* mu, int r,
                                 double delta, double s_guess, VectorXd& e, VectorXd& den,
                                 int max_iter = 200) {
  const double nb = std::sqrt(b.dot(b));
  if (nb == 0.0) {
    e.setZero();
    return 0.0;
  }
  double lo = 0.0;
  double hi = 0.0;
  for (Index i = 0; i < b.size(); ++i) {
    const double x = b[i] / D[i];
    hi += x * x;
  }
  hi = std::sqrt(hi);
  if (!(std::isfinite(hi) && delta > 0)) {
    std::ostringstream s;
    s << "the robust current solve got non-finite or invalid input (||b/D|| = " << hi
      << ", delta = " << delta << ")";
    throw CurrentLoopError(s.str());
  }
  const Index m = b.size();
  auto F = [&](double s, double& f, double& df) {
    double phi = 0.0, dphi = 0.0;
    for (int i = 0; i < r; ++i) {
      const double mi = mu[i];
      const double d = s * mi + delta;
      phi += mi * mi / d;
      dphi -= mi * mi * mi / (d * d);
    }
    double g2 = 0.0, g3 = 0.0;
    for (Index i = 0; i < m; ++i) {
      const double dn = D[i] + phi;
      den[i] = dn;
      const double b2 = b[i] * b[i];
      g2 += b2 / (dn * dn);
      g3 += b2 / (dn * dn * dn);
    }
    const double g = std::sqrt(g2);
    const double dg = g > 0 ? -g3 * dphi / g : 0.0;
    f = g - s;
    df = dg - 1.0;
  };
  double s = (s_guess > lo && s_guess < hi) ? s_guess : 0.5 * (lo + hi);
  for (int it = 0; it < max_iter; ++it) {
    double f, df;
    F(s, f, df);
    if (f > 0)
      lo = s;
    else
      hi = s;
    if (std::abs(f) <= 1e-14 * s || hi - lo <= 4e-16 * hi) {
      for (Index i = 0; i < m; ++i) e[i] = b[i] / den[i];
      return s;
    }
    double s_new = df != 0 ? s - f / df : -1.0;
    if (!(lo < s_new && s_new < hi)) s_new = 0.5 * (lo + hi);  // Newton left the bracket
    s = s_new;
  }
  std::ostringstream msg;
  msg << "the robust current solve did not converge in " << max_iter << " iterations (bracket ["
      << lo << ", " << hi << "] A, ||b|| = " << nb << " V)";
  throw CurrentLoopError(msg.str());
}

// The drives' law v(I) between two controller updates: VoltageOutput, PICurrentLoop or
// RobustCurrentLoop by kind. One object, refilled at every update (no allocation).
struct CurrentLoop {
  LoopKind kind = LoopKind::Voltage;
  VectorXd v_ff, I_ref;  // (m) [V], [A]
  VectorXd K;            // (m) K_d (robust) or K_p (PI) [V/A]
  VectorXd K_i, z;       // (m) PI integral gain [V/(A s)] and state [A s]
  double mu[3] = {0, 0, 0};
  int r = 0;             // number of robust bounds
  double delta = 1.0;    // [A V]
  double s_prev = -1.0;  // warm start of the robust solve (-1: none; reset by every update)
  bool any_Ki = false;   // np.any(K_i): the integral advances
  VectorXd e, b, D, den;  // workspace

  void resize(Index m) {
    v_ff.setZero(m); I_ref.setZero(m); K.setZero(m); K_i.setZero(m); z.setZero(m);
    e.setZero(m); b.setZero(m); D.setZero(m); den.setZero(m);
  }

  // CurrentLoop.voltage: the law's voltages (m) [V] at currents I [A], before any limit
  void voltage(const VectorXd& I, VectorXd& out) {
    switch (kind) {
      case LoopKind::Voltage:
        out = v_ff;
        break;
      case LoopKind::PI:
        out = v_ff.array() - K.array() * (I - I_ref).array() - K_i.array() * z.array();
        break;
      case LoopKind::Robust: {
        e = I - I_ref;
        out = v_ff.array() - K.array() * e.array();
        if (r) {
          const double s = std::sqrt(e.dot(e));
          double sum = 0.0;
          for (int i = 0; i < r; ++i) sum += mu[i] * mu[i] / (s * mu[i] + delta);
          out -= e * sum;
        }
        break;
      }
    }
  }

  // CurrentLoop.implicit_step: backward Euler L_a (I+ - I) / h = v(I+) - R_a I+ - emf with the
  // law inside; L_a [H], R_a [Ohm], v_max [V] (empty: no limit) of the true motors, emf [V],
  // h [s]. I_new may not alias I. The PI integral holds where it winds past the supply.
  void implicit_step(const VectorXd& I, const VectorXd& emf, const VectorXd& L_a,
                     const VectorXd& R_a, const VectorXd& v_max, double h, VectorXd& I_new) {
    switch (kind) {
      case LoopKind::Voltage:
        I_new = (v_ff.array() - emf.array() + (L_a.array() / h) * I.array()) /
                ((L_a.array() / h) + R_a.array());
        break;
      case LoopKind::PI: {
        D = (L_a.array() / h) + R_a.array() + K.array() + K_i.array() * h;
        b = v_ff.array() - K_i.array() * z.array() - R_a.array() * I_ref.array() - emf.array() +
            (L_a.array() / h) * (I - I_ref).array();
        e = b.array() / D.array();
        if (any_Ki) {
          if (v_max.size()) {  // anti-windup (PICurrentLoop.implicit_step)
            for (Index i = 0; i < e.size(); ++i) {
              const double zn = z[i] + h * e[i];
              const double v = v_ff[i] - K[i] * e[i] - K_i[i] * zn;
              if (!(std::abs(v) > v_max[i] && K_i[i] * e[i] * v < 0.0)) z[i] = zn;
            }
          } else {
            z = z + h * e;
          }
        }
        I_new = I_ref + e;
        break;
      }
      case LoopKind::Robust: {
        D = (L_a.array() / h) + R_a.array() + K.array();
        b = v_ff.array() - R_a.array() * I_ref.array() - emf.array() +
            (L_a.array() / h) * (I - I_ref).array();
        if (r)
          s_prev = solve_robust_error(b, D, mu, r, delta, s_prev, e, den);
        else
          e = b.array() / D.array();
        I_new = I_ref + e;
        break;
      }
    }
  }

  const char* type_name() const {
    return kind == LoopKind::Voltage ? "VoltageOutput"
           : kind == LoopKind::PI    ? "PICurrentLoop"
                                     : "RobustCurrentLoop";
  }
};

// ---------------------------------------------------------------------------------------------
// controllers/common.py

// torques_for: tau (m) [N m, N] with B1 tau = u (p); square B1: LU with the determinant screen,
// then the condition number; m > p: minimum-norm tau = B1^T (B1 B1^T)^{-1} u (weights 1).
struct TorquesFor {
  MatrixXd lu;  // LU factors (square) or of G (m > p)
  std::vector<int> piv;
  Eigen::JacobiSVD<MatrixXd> svd;
  MatrixXd G, Bm;
  VectorXd y, out;
  double tol = 1e-9;
  void resize(Index p, Index m) {
    lu.setZero(p, p);
    piv.assign(p, 0);
    svd = Eigen::JacobiSVD<MatrixXd>(p, p);
    if (m > p) G.setZero(p, p);
    Bm.setZero(p, p);
    y.setZero(p);
    out.setZero(m);
  }
  static double condition(const Eigen::JacobiSVD<MatrixXd>& svd) {
    const auto& sv = svd.singularValues();
    const Index n = sv.size();
    return sv(n - 1) > 0 ? sv(0) / sv(n - 1) : std::numeric_limits<double>::infinity();
  }
  const VectorXd& operator()(const MatrixXd& B1, const VectorXd& u) {
    const Index p = B1.rows(), m = B1.cols();
    if (m == p) {
      // dgesv and the cheap screen: |det| from the LU factors against Hadamard's bound
      lu = B1;
      const double det = dense::lu(lu.data(), p, piv.data());
      double bound = 1.0;
      for (Index i = 0; i < p; ++i) bound *= B1.row(i).norm();
      bool zero_pivot = false;
      for (Index i = 0; i < p; ++i) zero_pivot |= lu(i, i) == 0.0;
      if (!zero_pivot && det > tol * bound) {
        out = u;
        dense::lu_solve(lu.data(), p, piv.data(), out.data());
        return out;
      }
      Bm = B1;
      svd.compute(Bm);
      if (condition(svd) < 1.0 / tol && !zero_pivot) {  // np.linalg.solve(B1, u)
        out = u;
        dense::lu_solve(lu.data(), p, piv.data(), out.data());
        return out;
      }
    }
    if (m > p) {
      G.noalias() = B1 * B1.transpose();
      svd.compute(G);
      if (condition(svd) < 1.0 / tol) {
        lu = G;
        dense::lu(lu.data(), p, piv.data());
        y = u;
        dense::lu_solve(lu.data(), p, piv.data(), y.data());
        out.noalias() = B1.transpose() * y;
        return out;
      }
    }
    // the error path (allocation allowed): the rank and the best residual, as Python reports
    Eigen::JacobiSVD<MatrixXd> full(B1, Eigen::ComputeThinU | Eigen::ComputeThinV);
    const double smax = full.singularValues().size() ? full.singularValues()(0) : 0.0;
    full.setThreshold(std::max<double>(p, m) * std::numeric_limits<double>::epsilon());
    const Index rank = smax > 0 ? full.rank() : 0;
    const VectorXd best = full.solve(u);
    const double res = (B1 * best - u).norm();
    std::ostringstream s;
    s.precision(3);
    s << "the motors cannot realize the commanded generalized force: B1 = H^T B is " << p << " x "
      << m << " with rank " << rank << " (needs rank " << p << "); the best the motors can do "
      << "misses u by " << res << " N/N m. Add motors on the unactuated directions or choose "
      << "other motion coordinates.";
    throw ActuationError(s.str());
  }
};

// ---------------------------------------------------------------------------------------------
// the laws (controllers/laws.py) and their composition (controllers/hybrid.py)

enum class MotionKind { Passivity = 0, Robust = 1, ComputedTorque = 2, PD = 3 };
enum class ForceKind { Nominal = 0, Printed = 1, BoundaryLayer = 2 };
enum class DriveLoop { Robust = 0, P = 1, PI = 2, Voltage = 3 };

// The gains as the laws hold them after Law.reset (sized vectors; names as in laws.py).
struct Gains {
  // motion (p - k): PassivityMotionLaw / RobustMotionLaw K_p, k_zeta, K_i, W;
  // ComputedTorqueMotionLaw K_pp, K_v; PDMotionLaw K_p, K_v
  VectorXd K_p, k_zeta, K_i, W, K_pp, K_v;
  double c[5] = {8, 8, 8, 8, 8};  // RobustMotionLaw.c (PrintedForceLaw.c: c_force)
  double rho = 0.05;
  // force (k)
  VectorXd K_f, K_fI;
  double c_force[5] = {8, 8, 8, 8, 8};
  double chi[3] = {20, 5, 5};
  double kappa_f = 0.5;
  // drive (m)
  VectorXd K_d, K_iI;
  double tau_filter = 1e-3;  // [s]
  double alpha[3] = {0.008, 4.0, 0.03};
  // DeltaSchedule
  bool has_schedule = true;
  double delta_a = 0.1, delta_b = 0.5, delta_c = 1e-3;
};

// the controller's (nominal) motors
struct NominalMotors {
  VectorXd L_a, R_a, K_e, K_N, G_r;
  VectorXd v_max;  // [V], empty: no limit (the anti-windup's supply)
};

// one row of the tabulated reference (pointers into the table)
struct ReferenceRow {
  const double* zeta;
  const double* zeta_dot;
  const double* zeta_ddot;
  const double* lambda_d;
};

// the diagnostics of one update (diag_<name> in the log)
struct Diagnostics {
  VectorXd e_zeta, e_lambda, u_a, u_b, r, I_d;
  double delta = 0.0;
  bool has_r = false;  // the motion law has a sliding variable r (passivity, robust)
};

class HybridController {
 public:
  MotionKind motion = MotionKind::Robust;
  ForceKind force = ForceKind::Nominal;
  DriveLoop drive = DriveLoop::Robust;
  Gains g;
  NominalMotors mot;
  std::vector<int> motor_q_index;  // CurrentDrive._idx_motor: q index of each motor's joint
  std::vector<int> zeta_q_index;   // ConstrainedModel.zeta_indices
  Diagnostics diag;
  CurrentLoop loop;

  // The ControlNeeds flags of evaluate_control() the laws read.
  int needs() const {
    int f = 0;
    if (force == ForceKind::Nominal) f |= kNeedCG1;
    if (motion == MotionKind::ComputedTorque) f |= kNeedCG1 | kNeedML;
    if (motion == MotionKind::PD) f |= kNeedGravity;
    return f;
  }

  // Sizes the workspace (p independent coordinates, k contacts, m motors); checks the gains'
  // sizes. Call after the public members are filled.
  void configure(Index p, Index k, Index m) {
    const Index nz = p - k;
    p_ = p; k_ = k; m_ = m;
    auto need = [](const VectorXd& x, Index n, const char* name) {
      if (x.size() != n) {
        std::ostringstream s;
        s << "gain " << name << ": expected " << n << " values, got " << x.size();
        throw std::invalid_argument(s.str());
      }
    };
    switch (motion) {
      case MotionKind::Passivity:
      case MotionKind::Robust:
        need(g.K_p, nz, "K_p"); need(g.k_zeta, nz, "k_zeta"); need(g.K_i, nz, "K_i");
        if (motion == MotionKind::Robust) need(g.W, nz, "W");
        break;
      case MotionKind::ComputedTorque:
        need(g.K_pp, nz, "K_pp"); need(g.K_v, nz, "K_v");
        break;
      case MotionKind::PD:
        need(g.K_p, nz, "K_p"); need(g.K_v, nz, "K_v");
        break;
    }
    need(g.K_f, k, "K_f");
    if (force != ForceKind::Printed) need(g.K_fI, k, "K_fI");
    need(g.K_d, m, "K_d");
    if (drive == DriveLoop::PI) need(g.K_iI, m, "K_iI");
    need(mot.L_a, m, "L_a"); need(mot.R_a, m, "R_a"); need(mot.K_e, m, "K_e");
    need(mot.K_N, m, "K_N"); need(mot.G_r, m, "G_r");
    if (static_cast<Index>(motor_q_index.size()) != m ||
        static_cast<Index>(zeta_q_index.size()) != nz)
      throw std::invalid_argument("motor_q_index needs m entries and zeta_q_index p - k");
    LtL_.setZero(nz, nz);
    LtLc_.setZero(nz, nz);
    tf_.resize(p, m);
    e_.setZero(nz); ed_.setZero(nz); el_.setZero(k); ua_.setZero(nz); ub_.setZero(k);
    zr_d_.setZero(nz); zr_dd_.setZero(nz); int_r_.setZero(nz); int_el_.setZero(k);
    Lpt_ua_.setZero(p); u_.setZero(p); tmp_nz_.setZero(nz); tmp_p_.setZero(p);
    I_f_.setZero(m); I_raw_.setZero(m); I_d_dot_.setZero(m); omega_.setZero(m);
    v_ff_.setZero(m); omega_d_.setZero(m); zdL_.setZero(p); zl_.setZero(k); v_cmd_.setZero(m);
    diag.e_zeta.setZero(nz); diag.e_lambda.setZero(k); diag.u_a.setZero(nz);
    diag.u_b.setZero(k); diag.r.setZero(nz); diag.I_d.setZero(m);
    loop.resize(m);
    eig_nz_ = Eigen::SelfAdjointEigenSolver<MatrixXd>(nz);
    ZZt_.setZero(k, k);
    eig_k_ = Eigen::SelfAdjointEigenSolver<MatrixXd>(std::max<Index>(k, 1));
    reset(0.0);
  }

  // HybridController.reset: integrators, filters and the PI integral cleared
  void reset(double t0) {
    int_r_.setZero(); int_el_.setZero(); t_last_ = t0; filter_started_ = false;
    pi_started_ = false; loop.z.setZero(); loop.s_prev = -1.0; hold_ = false;
  }

  // DeltaSchedule.__call__
  double delta(double t) const { return g.delta_a * std::exp(-g.delta_b * t) + g.delta_c; }

  // HybridController.update: the measured (t [s], q, v, I, lambda_h), the reference row and the
  // nominal model's evaluate_control() terms at (q, v) in; the drives' current loop out.
  CurrentLoop& update(double t, const VectorXd& q, const VectorXd& v, const VectorXd& I,
                      const VectorXd& lambda_h, const ReferenceRow& ref, const Terms& tm) {
    const Index nz = p_ - k_;
    const double dt = t - t_last_;
    t_last_ = t;
    const double dl = g.has_schedule ? delta(t) : 0.0;
    Eigen::Map<const VectorXd> zeta_d(ref.zeta, nz), zeta_dot_d(ref.zeta_dot, nz),
        zeta_ddot_d(ref.zeta_ddot, nz), lambda_d(ref.lambda_d, k_);
    for (Index i = 0; i < nz; ++i) e_(i) = q(zeta_q_index[i]) - zeta_d(i);
    ed_ = tm.zeta_dot - zeta_dot_d;
    el_ = lambda_h - lambda_d;

    // the motion law: u_a
    diag.has_r = false;
    switch (motion) {
      case MotionKind::Passivity:
      case MotionKind::Robust: {
        // PassivityMotionLaw.sliding
        diag.r = ed_ + g.k_zeta.cwiseProduct(e_);
        diag.has_r = true;
        if (!hold_) int_r_ += diag.r * dt;  // anti-windup: held while the drives saturate
        ua_ = (-g.K_p).cwiseProduct(diag.r) - g.K_i.cwiseProduct(int_r_);
        if (motion == MotionKind::Robust) {
          zr_d_ = zeta_dot_d - g.k_zeta.cwiseProduct(e_);
          zr_dd_ = zeta_ddot_d - g.k_zeta.cwiseProduct(ed_);
          const double nzr = norm(zr_d_);
          const double Phi = g.c[0] * norm(zr_dd_) + g.c[1] * nzr +
                             g.c[2] * norm(tm.zeta_dot) * nzr + g.c[3] + g.c[4];
          const double gam = std::max(norm(diag.r), g.rho);
          ua_ -= g.W.cwiseProduct(diag.r) * (Phi * Phi / (Phi * gam + dl));
        }
        break;
      }
      case MotionKind::ComputedTorque:
        // M_L a + C_L zeta' + G_L = M_L a + L^T (Cbar zeta' + G1)
        tmp_nz_ = zeta_ddot_d - g.K_v.cwiseProduct(ed_) - g.K_pp.cwiseProduct(e_);
        ua_.noalias() = tm.M_L * tmp_nz_;
        ua_.noalias() += tm.L.transpose() * tm.CG1;
        break;
      case MotionKind::PD:
        ua_ = tm.G_L - g.K_p.cwiseProduct(e_) - g.K_v.cwiseProduct(ed_);
        break;
    }
    // L^{+T} u_a = L (L^T L)^{-1} u_a (l_plus_t(L) @ u_a, without forming L^{+T})
    LtL_.noalias() = tm.L.transpose() * tm.L;
    LtLc_ = LtL_;
    if (!dense::cholesky(LtLc_.data(), nz)) throw std::runtime_error("L^T L is not positive definite");
    tmp_nz_ = ua_;
    dense::chol_solve(LtLc_.data(), nz, tmp_nz_.data());
    Lpt_ua_.noalias() = tm.L * tmp_nz_;

    // the force law: u_b (ForceLaw.integrate first, in every law)
    if (!hold_) int_el_ += el_ * dt;  // anti-windup: held while the drives saturate
    switch (force) {
      case ForceKind::Nominal:
        // w_hat = Z (Cbar zeta' + G1 - L^{+T} u_a); u_b = lambda_d - w_hat - K_f e_l - K_fI z
        tmp_p_ = tm.CG1 - Lpt_ua_;
        zl_.noalias() = tm.Z * tmp_p_;
        ub_ = lambda_d - zl_;
        ub_ -= g.K_f.cwiseProduct(el_);
        ub_ -= g.K_fI.cwiseProduct(int_el_);
        break;
      case ForceKind::Printed: {
        // chi = c1 ||Z|| ||L^{+T}|| ||zeta_d''||; u_b = chi^2/(chi + delta) + lambda_d - K_f e_l
        // with ||L^{+T}||_2 = 1 / sigma_min(L) = 1 / sqrt(lambda_min(L^T L))
        const double nL = 1.0 / std::sqrt(min_eigenvalue(eig_nz_, LtL_));
        const double chi = g.c_force[0] * spectral_norm_Z(tm.Z) * nL * norm(zeta_ddot_d);
        const double a = chi * chi / (chi + dl);
        ub_ = (a + lambda_d.array()) - g.K_f.array() * el_.array();
        break;
      }
      case ForceKind::BoundaryLayer: {
        const double nzd = norm(tm.zeta_dot);
        zl_.noalias() = tm.Z * Lpt_ua_;
        const double chi =
            spectral_norm_Z(tm.Z) * (g.chi[0] + g.chi[1] * nzd + g.chi[2] * (nzd * nzd)) +
            norm(zl_);
        const double dlf = std::max(g.has_schedule ? dl : 0.0, chi * chi / g.kappa_f);
        const double c2 = chi * chi;
        ub_ = lambda_d.array() - g.K_f.array() * el_.array() - g.K_fI.array() * int_el_.array() -
              el_.array() * c2 / (chi * el_.array().abs() + dlf);
        break;
      }
    }

    // u = L^{+T} u_a - J1^T u_b, B1 tau = u
    u_ = Lpt_ua_;
    u_.noalias() -= tm.J1.transpose() * ub_;
    const VectorXd& tau = tf_(tm.B1, u_);

    // CurrentDrive
    I_raw_ = tau.array() / (mot.G_r.array() * mot.K_N.array());
    if (g.tau_filter > 0) {
      if (!filter_started_) {  // the filter starts from the measured currents
        I_f_ = I;
        filter_started_ = true;
      } else {
        I_f_ = I_raw_ + (I_f_ - I_raw_) * std::exp(-std::max(dt, 0.0) / g.tau_filter);
      }
      I_d_dot_ = (I_raw_ - I_f_) / g.tau_filter;
    } else {
      I_f_ = I_raw_;
      I_d_dot_.setZero();
    }
    for (Index i = 0; i < m_; ++i) omega_(i) = mot.G_r(i) * v(motor_q_index[i]);
    v_ff_ = mot.L_a.array() * I_d_dot_.array() + mot.R_a.array() * I_f_.array() +
            mot.K_e.array() * omega_.array();
    loop.v_ff = v_ff_;
    loop.I_ref = I_f_;
    loop.K = g.K_d;
    loop.s_prev = -1.0;  // a new RobustCurrentLoop: no warm start
    switch (drive) {
      case DriveLoop::Robust: {
        zdL_.noalias() = tm.L * zeta_dot_d;
        omega_d_.noalias() = tm.B1.transpose() * zdL_;
        omega_d_ = mot.G_r.cwiseProduct(omega_d_);
        loop.kind = LoopKind::Robust;
        loop.r = 3;
        loop.mu[0] = g.alpha[0] * norm(I_d_dot_);
        loop.mu[1] = g.alpha[1] * norm(I_f_);
        loop.mu[2] = g.alpha[2] * norm(omega_d_);
        loop.delta = dl;
        break;
      }
      case DriveLoop::P:
        loop.kind = LoopKind::PI;
        loop.K_i.setZero();
        loop.any_Ki = false;
        loop.z.setZero();
        break;
      case DriveLoop::PI:
        loop.kind = LoopKind::PI;
        loop.K_i = g.K_iI;
        loop.any_Ki = (g.K_iI.array() != 0).any();
        if (!pi_started_) {  // afterwards the integral carries over between updates
          loop.z.setZero();
          pi_started_ = true;
        }
        break;
      case DriveLoop::Voltage:
        loop.kind = LoopKind::Voltage;
        break;
    }
    // anti-windup: a command past a drive's supply at the measured currents holds the
    // integrators at the next update (HybridController.update)
    hold_ = false;
    if (mot.v_max.size()) {
      loop.voltage(I, v_cmd_);
      for (Index i = 0; i < m_; ++i) hold_ = hold_ || std::abs(v_cmd_[i]) > mot.v_max[i];
    }
    diag.e_zeta = e_;
    diag.e_lambda = el_;
    diag.u_a = ua_;
    diag.u_b = ub_;
    diag.I_d = I_f_;
    diag.delta = dl;
    return loop;
  }

 private:
  static double norm(const VectorXd& x) { return std::sqrt(x.dot(x)); }
  template <class V>
  static double norm(const Eigen::MatrixBase<V>& x) { return std::sqrt(x.dot(x)); }

  static double min_eigenvalue(Eigen::SelfAdjointEigenSolver<MatrixXd>& eig, const MatrixXd& S) {
    if (S.rows() == 1) return S(0, 0);
    eig.compute(S, Eigen::EigenvaluesOnly);
    return eig.eigenvalues().minCoeff();
  }

  static double max_eigenvalue(Eigen::SelfAdjointEigenSolver<MatrixXd>& eig, const MatrixXd& S) {
    if (S.rows() == 1) return S(0, 0);
    eig.compute(S, Eigen::EigenvaluesOnly);
    return eig.eigenvalues().maxCoeff();
  }

  // ||Z||_2 (k, p)
  double spectral_norm_Z(const MatrixXd& Z) {
    if (Z.rows() == 1) return Z.norm();
    ZZt_.noalias() = Z * Z.transpose();
    return std::sqrt(max_eigenvalue(eig_k_, ZZt_));
  }

  Index p_ = 0, k_ = 0, m_ = 0;
  TorquesFor tf_;
  VectorXd e_, ed_, el_, ua_, ub_, zr_d_, zr_dd_, int_r_, int_el_, Lpt_ua_, u_, tmp_nz_, tmp_p_,
      I_f_, I_raw_, I_d_dot_, omega_, v_ff_, omega_d_, zdL_, zl_, v_cmd_;
  MatrixXd LtL_, LtLc_, ZZt_;
  Eigen::SelfAdjointEigenSolver<MatrixXd> eig_nz_, eig_k_;
  double t_last_ = 0.0;
  bool filter_started_ = false, pi_started_ = false, hold_ = false;
};

}  // namespace mobman
