// mobman::SensorSuite: the C++ mirror of mobman_pin/plant/sensors.py (SensorSuite.measure):
// what the controller measures at each control instant instead of the plant's exact state.
// Same operations in the same order as the Python reference (quantization by round-half-even,
// the first-order low-passes, bias, saturation, the delay lines). The Gaussian noise is not
// drawn here: each channel's stream is drawn in Python from its seeded generator
// (numpy.random.default_rng(SeedSequence(seed, spawn_key=(i,)))) in the order SensorSuite draws
// it, one row per control instant, and handed over as a table, so both engines see the same
// numbers (tests/test_engines.py).
//
// The base pose (SensorSuite._pose): the truth, the wheel odometry (integrated from the measured
// wheel angles with the (3, 2) map M, the heading at the middle of each period; odometry_step in
// sensors.py), or an external pose sensor (the truth plus its own noise); the base velocities
// from the wheels' through M at the measured heading with odometry (SensorSuite._base_velocity).
//
// Units: q [m, rad], v [m/s, rad/s], I [A], lambda [N]; dt_control [s]. measure() allocates
// nothing (the delay lines are sized by configure()).
#pragma once

#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace mobman {

// A transport delay of d samples (the first sample repeats until the line fills): the output
// of call i is the input of call max(i - d, 0). A ring of d + 1 rows.
struct DelayLine {
  int d = 0;
  long calls = 0;
  Eigen::MatrixXd ring;  // (size, d + 1), column j holds the sample of call j mod (d + 1)
  void configure(int delay, Eigen::Index size) {
    d = delay;
    calls = 0;
    ring.setZero(size, d > 0 ? d + 1 : 0);
  }
  // x in, the delayed sample out (out may not alias x)
  void apply(const Eigen::VectorXd& x, Eigen::VectorXd& out) {
    if (d == 0) {
      out = x;
      return;
    }
    const long w = d + 1;
    ring.col(calls % w) = x;
    const long src = calls >= d ? calls - d : 0;
    out = ring.col(src % w);
    ++calls;
  }
};

struct SensorSpec {
  double dt_control = 1e-3;  // [s]
  // [sensors.encoders]: noise std and quantization step per coordinate (0: none)
  bool encoders = false;
  Eigen::VectorXd enc_std, enc_step;  // (n)
  bool enc_noise = false, enc_quant = false;
  int enc_delay = 0;
  // [sensors.velocity]: "measured" (noise) or "differentiated" (of the measured encoders)
  bool velocity = false, vel_differentiated = false;
  double vel_std = 0.0, vel_beta = 1.0;  // [m/s, rad/s], the low-pass gain (1: none)
  int vel_delay = 0;
  // [sensors.force]
  bool force = false;
  double f_std = 0.0, f_bias = 0.0, f_beta = 1.0, f_sat = 0.0;  // [N], [N], -, [N]
  int f_delay = 0;
  // [sensors.current]
  bool current = false;
  double c_std = 0.0, c_res = 0.0;  // [A]
  int c_delay = 0;
  // the base pose: 0 the truth, 1 wheel odometry, 2 an external pose sensor
  int pose = 0;
  Eigen::Index ix = 0, iy = 1, ith = 2, iwl = 0, iwr = 0;  // indices in q of x, y, theta, wheels
  double odo[6] = {0, 0, 0, 0, 0, 0};  // M (3, 2) row-major: (ds_x, ds_y, dtheta) per dphi
  double pose_std_xy = 0.0, pose_std_th = 0.0;  // [m], [rad] (external)
};

// The noise tables (row-major, one row per control instant; nullptr: the channel draws none).
struct SensorNoise {
  const double* enc = nullptr;    // (n_rows, n)
  const double* vel = nullptr;    // (n_rows, n)
  const double* force = nullptr;  // (n_rows, k)
  const double* cur = nullptr;    // (n_rows, m)
  const double* pose = nullptr;   // (n_rows, 3): x, y, theta (external)
  long n_rows = 0;
};

// Q(x) = s round(x / s) per entry with s > 0, round half to even (numpy.round); an entry whose
// x / s is not finite (a step below the spacing of x's doubles) is left as it is.
inline double quantize(double x, double s) {
  if (!(s > 0)) return x;
  const double r = x / s;
  return std::isfinite(r) ? s * std::nearbyint(r) : x;
}

class SensorSuite {
 public:
  SensorSpec spec;
  SensorNoise noise;
  // the last measurement (SensorSuite.last: q_meas, v_meas, I_meas, lambda_meas)
  Eigen::VectorXd q_m, v_m, I_m, lam_m;

  void configure(Eigen::Index n, Eigen::Index m, Eigen::Index k) {
    n_ = n; m_ = m; k_ = k;
    if (spec.encoders && (spec.enc_std.size() != n || spec.enc_step.size() != n))
      throw std::invalid_argument("sensors: enc_std and enc_step need one value per coordinate");
    if (spec.pose < 0 || spec.pose > 2)
      throw std::invalid_argument("sensors: pose is 0 (truth), 1 (odometry) or 2 (external)");
    if (spec.pose != 0)
      for (Eigen::Index i : {spec.ix, spec.iy, spec.ith, spec.iwl, spec.iwr})
        if (i < 0 || i >= n) throw std::invalid_argument("sensors: a pose index is out of range");
    qe_.setZero(n); ve_.setZero(n); fe_.setZero(k); ce_.setZero(m);
    q_prev_.setZero(n); v_filt_.setZero(n); f_filt_.setZero(k); raw_.setZero(n);
    q_m.setZero(n); v_m.setZero(n); I_m.setZero(m); lam_m.setZero(k);
    dq_.configure(spec.encoders ? spec.enc_delay : 0, n);
    dv_.configure(spec.velocity ? spec.vel_delay : 0, n);
    df_.configure(spec.force ? spec.f_delay : 0, k);
    dc_.configure(spec.current ? spec.c_delay : 0, m);
    reset();
  }
  void reset() {
    have_q_prev_ = have_v_filt_ = have_f_filt_ = have_odo_ = false;
    dq_.calls = dv_.calls = df_.calls = dc_.calls = 0;
  }
  // whether the controller's q or v differ from the truth (the nominal model's shortcuts that
  // hold on the constraint manifolds do not apply then)
  bool moves_state() const { return spec.encoders || spec.velocity || spec.pose != 0; }

  // SensorSuite.measure at control instant j (the noise tables' row): into q_m, v_m, I_m, lam_m
  void measure(long j, const Eigen::VectorXd& q, const Eigen::VectorXd& v,
               const Eigen::VectorXd& I, const Eigen::VectorXd& lam) {
    const SensorSpec& s = spec;
    // encoders: q_m = Q(q + n_q)
    if (!s.encoders) {
      qe_ = q;
    } else {
      if (s.enc_noise) {
        const double* r = row(noise.enc, j, n_, "encoders");
        for (Eigen::Index i = 0; i < n_; ++i) qe_[i] = q[i] + s.enc_std[i] * r[i];
      } else {
        qe_ = q;
      }
      if (s.enc_quant)
        for (Eigen::Index i = 0; i < n_; ++i) qe_[i] = quantize(qe_[i], s.enc_step[i]);
    }
    // the base pose
    if (s.pose == 2) {
      if (s.pose_std_xy > 0 || s.pose_std_th > 0) {
        const double* r = row(noise.pose, j, 3, "pose");
        qe_[s.ix] = q[s.ix] + s.pose_std_xy * r[0];
        qe_[s.iy] = q[s.iy] + s.pose_std_xy * r[1];
        qe_[s.ith] = q[s.ith] + s.pose_std_th * r[2];
      } else {
        qe_[s.ix] = q[s.ix];
        qe_[s.iy] = q[s.iy];
        qe_[s.ith] = q[s.ith];
      }
    } else if (s.pose == 1) {
      const double phi_l = qe_[s.iwl], phi_r = qe_[s.iwr];
      if (!have_odo_) {  // the first instant: the true initial pose
        odo_x_ = q[s.ix];
        odo_y_ = q[s.iy];
        odo_th_ = q[s.ith];
        have_odo_ = true;
      } else {
        const double dl = phi_l - phi_l_prev_, dr = phi_r - phi_r_prev_;
        const double* M = s.odo;
        const double dsx = M[0] * dl + M[1] * dr;
        const double dsy = M[2] * dl + M[3] * dr;
        const double dth = M[4] * dl + M[5] * dr;
        const double th = odo_th_ + 0.5 * dth;
        const double c = std::cos(th), sn = std::sin(th);
        odo_x_ = odo_x_ + (c * dsx - sn * dsy);
        odo_y_ = odo_y_ + (sn * dsx + c * dsy);
        odo_th_ = odo_th_ + dth;
      }
      phi_l_prev_ = phi_l;
      phi_r_prev_ = phi_r;
      qe_[s.ix] = odo_x_;
      qe_[s.iy] = odo_y_;
      qe_[s.ith] = odo_th_;
    }
    // velocity
    if (!s.velocity) {
      ve_ = v;
    } else if (!s.vel_differentiated) {
      if (s.vel_std > 0) {
        const double* r = row(noise.vel, j, n_, "velocity");
        for (Eigen::Index i = 0; i < n_; ++i) ve_[i] = v[i] + s.vel_std * r[i];
      } else {
        ve_ = v;
      }
    } else {
      // raw = (q_m - q_prev) / dt (0 at the first instant), then the low-pass
      if (!have_q_prev_)
        raw_.setZero(n_);
      else
        raw_ = (qe_ - q_prev_) / s.dt_control;
      q_prev_ = qe_;
      have_q_prev_ = true;
      if (!have_v_filt_ || s.vel_beta == 1.0)
        v_filt_ = raw_;
      else
        v_filt_ = v_filt_ + s.vel_beta * (raw_ - v_filt_);
      have_v_filt_ = true;
      ve_ = v_filt_;
    }
    // odometry: the base velocities from the wheels' at the measured heading
    if (s.pose == 1 && !(s.velocity && s.vel_differentiated)) {
      const double wl = ve_[s.iwl], wr = ve_[s.iwr];
      const double* M = s.odo;
      const double bx = M[0] * wl + M[1] * wr;
      const double by = M[2] * wl + M[3] * wr;
      const double w = M[4] * wl + M[5] * wr;
      const double c = std::cos(qe_[s.ith]), sn = std::sin(qe_[s.ith]);
      ve_[s.ix] = c * bx - sn * by;
      ve_[s.iy] = sn * bx + c * by;
      ve_[s.ith] = w;
    }
    // force: clip(F(lambda) + bias + n_f)
    if (!s.force) {
      fe_ = lam;
    } else {
      if (!have_f_filt_ || s.f_beta == 1.0)
        f_filt_ = lam;
      else
        f_filt_ = f_filt_ + s.f_beta * (lam - f_filt_);
      have_f_filt_ = true;
      fe_ = f_filt_;
      if (s.f_bias != 0.0) fe_ = fe_.array() + s.f_bias;
      if (s.f_std > 0) {
        const double* r = row(noise.force, j, k_, "force");
        for (Eigen::Index i = 0; i < k_; ++i) fe_[i] = fe_[i] + s.f_std * r[i];
      }
      if (s.f_sat > 0)
        for (Eigen::Index i = 0; i < k_; ++i) fe_[i] = std::min(std::max(fe_[i], -s.f_sat), s.f_sat);
    }
    // current: I_m = Q(I + n_I)
    if (!s.current) {
      ce_ = I;
    } else {
      if (s.c_std > 0) {
        const double* r = row(noise.cur, j, m_, "current");
        for (Eigen::Index i = 0; i < m_; ++i) ce_[i] = I[i] + s.c_std * r[i];
      } else {
        ce_ = I;
      }
      if (s.c_res > 0)
        for (Eigen::Index i = 0; i < m_; ++i) ce_[i] = quantize(ce_[i], s.c_res);
    }
    dq_.apply(qe_, q_m);
    dv_.apply(ve_, v_m);
    dc_.apply(ce_, I_m);
    df_.apply(fe_, lam_m);
  }

 private:
  const double* row(const double* table, long j, Eigen::Index cols, const char* what) const {
    if (!table || j >= noise.n_rows)
      throw std::logic_error(std::string("sensors: the ") + what + " noise table has no row " +
                             std::to_string(j));
    return table + j * cols;
  }
  Eigen::Index n_ = 0, m_ = 0, k_ = 0;
  Eigen::VectorXd qe_, ve_, fe_, ce_, q_prev_, v_filt_, f_filt_, raw_;
  bool have_q_prev_ = false, have_v_filt_ = false, have_f_filt_ = false, have_odo_ = false;
  double odo_x_ = 0.0, odo_y_ = 0.0, odo_th_ = 0.0, phi_l_prev_ = 0.0, phi_r_prev_ = 0.0;
  DelayLine dq_, dv_, df_, dc_;
};

}  // namespace mobman
