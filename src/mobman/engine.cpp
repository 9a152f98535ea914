// mobman::ClosedLoop: simulate() of mobman_pin/sim/loop.py in C++; the comments name the
// Python lines each block mirrors.
#include "mobman/engine.hpp"

#include <chrono>
#include <cmath>
#include <limits>
#include <sstream>

#include <pinocchio/algorithm/rnea.hpp>

namespace mobman {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

void copy_row(double* dst, const VectorXd& x) {
  for (Index i = 0; i < x.size(); ++i) dst[i] = x[i];
}

double max_abs(const VectorXd& x) { return x.size() ? x.cwiseAbs().maxCoeff() : 0.0; }

}  // namespace

ClosedLoop::ClosedLoop(ConstrainedModel& plant, ConstrainedModel& nominal, bool shared,
                       MotorSet motors, std::vector<int> motor_v_index,
                       HybridController controller, LoopSettings settings,
                       std::string controller_label)
    : plant_(plant),
      nominal_(nominal),
      shared_(shared),
      mot_(std::move(motors)),
      motor_v_index_(std::move(motor_v_index)),
      ctrl_(std::move(controller)),
      set_(settings),
      label_(std::move(controller_label)) {
  n_ = plant_.n();
  m_ = plant_.m();
  k_h_ = plant_.k();
  l_ = plant_.l();
  nz_ = plant_.p() - plant_.k();
  nd_ = 0;
  if (nominal_.n() != n_ || nominal_.m() != m_ || nominal_.k() != k_h_)
    throw std::invalid_argument("the nominal model must have the plant's sizes (n, m, k)");
  auto need = [&](const VectorXd& x, const char* name) {
    if (x.size() != m_) {
      std::ostringstream s;
      s << "motor parameter " << name << ": expected " << m_ << " values, got " << x.size();
      throw std::invalid_argument(s.str());
    }
  };
  need(mot_.L_a, "L_a"); need(mot_.R_a, "R_a"); need(mot_.K_e, "K_e"); need(mot_.K_N, "K_N");
  need(mot_.G_r, "G_r");
  if (mot_.v_max.size()) need(mot_.v_max, "v_max");
  if (static_cast<Index>(motor_v_index_.size()) != m_)
    throw std::invalid_argument("motor_v_index needs one index per motor");
  for (int i : motor_v_index_)
    if (i < 0 || i >= n_) throw std::invalid_argument("motor_v_index out of range");
  if (set_.dt_sim <= 0 || set_.control_every < 1 || set_.log_every < 1 || set_.substeps < 1 ||
      set_.n_steps < 0)
    throw std::invalid_argument("invalid loop settings (dt_sim > 0, control_every, log_every, "
                                "substeps >= 1, n_steps >= 0)");
  ctrl_.configure(plant_.p(), k_h_, m_);
  needs_ = ctrl_.needs();
  GrKN_ = mot_.G_r.cwiseProduct(mot_.K_N);  // Plant.torque_per_current
  for (VectorXd* x : {&tau_, &omega_, &emf_, &Iw_, &Inew_, &I_new_, &I_mean_, &acc_, &vsum_,
                      &volt_, &vmean_, &dI_, &I_})
    x->setZero(m_);
  for (VectorXd* x : {&dist_, &a1_, &a2_, &qp_, &vp_, &v_prev_, &a1_prev_, &qd_, &q_, &v_})
    x->setZero(n_);
  // ConstrainedModel.zeta_indices of the plant (partition): ind[zi]
  const ModelSpec& sp = plant_.spec();
  plant_zeta_.resize(nz_);
  for (Index j = 0; j < nz_; ++j) plant_zeta_[j] = sp.independent[sp.motion[j]];
}

void ClosedLoop::set_tables(const Tables& tables) {
  tab_ = tables;
  nd_ = static_cast<Index>(tab_.dist_index.size());
  for (int i : tab_.dist_index)
    if (i < 0 || i >= n_) throw std::invalid_argument("disturbance index out of range");
  if (nd_ && (!tab_.dist || !tab_.dist_next))
    throw std::invalid_argument("the disturbance tables are missing");
  const long need_ref = set_.n_steps / set_.control_every + 1;
  if (tab_.n_ref < need_ref || !tab_.zeta || !tab_.zeta_dot || !tab_.zeta_ddot ||
      (k_h_ && !tab_.lambda_d)) {
    std::ostringstream s;
    s << "the reference table needs " << need_ref << " rows (one per control instant), got "
      << tab_.n_ref;
    throw std::invalid_argument(s.str());
  }
}

void ClosedLoop::set_logs(const LogBuffers& logs) { log_ = logs; }

void ClosedLoop::start(const VecRef& q0, const VecRef& v0, const VecRef& I0) {
  if (q0.size() != n_ || v0.size() != n_ || I0.size() != m_)
    throw std::invalid_argument("q0, v0 need nv entries and I0 one per motor");
  q_ = q0;
  v_ = v0;
  I_ = I0;
  ctrl_.reset(0.0);  // controller.reset(nominal, 0.0)
  k_ = 0;
  li_ = 0;
  sat_count_ = 0;
  done_ = false;
  have_cmd_ = false;
  have_prev_ = false;
  fault_ = Fault();
  ref_row_ = 0;
  loop_name_ = "";
  started_ = true;
}

// Plant.electrical_advance(I, loop, v, dt_sim)
void ClosedLoop::electrical_advance() {
  const int ns = set_.substeps;
  const double hs = set_.dt_sim / ns;
  for (Index i = 0; i < m_; ++i) omega_[i] = mot_.G_r[i] * v_[motor_v_index_[i]];
  emf_ = mot_.K_e.cwiseProduct(omega_);
  acc_ = 0.5 * I_;
  vsum_.setZero();
  sat_ = false;
  Iw_ = I_;
  const bool limit = mot_.v_max.size() > 0;
  CurrentLoop& loop = ctrl_.loop;
  for (int s = 0; s < ns; ++s) {
    loop.implicit_step(Iw_, emf_, mot_.L_a, mot_.R_a, hs, Inew_);
    loop.voltage(Inew_, volt_);
    if (limit) {
      bool clipped = false;
      for (Index i = 0; i < m_; ++i) clipped |= std::abs(volt_[i]) > mot_.v_max[i];
      if (clipped) {
        sat_ = true;
        for (Index i = 0; i < m_; ++i)
          volt_[i] = std::min(std::max(volt_[i], -mot_.v_max[i]), mot_.v_max[i]);
        // MotorParameters.step_current(I, vc, omega, hs)
        for (Index i = 0; i < m_; ++i) {
          const double I_inf = (volt_[i] - mot_.K_e[i] * omega_[i]) / mot_.R_a[i];
          const double ah = (hs / mot_.L_a[i]) * mot_.R_a[i];
          Inew_[i] = Iw_[i] * std::exp(-ah) - I_inf * std::expm1(-ah);
        }
      }
    }
    vsum_ += volt_;
    Iw_ = Inew_;
    if (s < ns - 1)
      acc_ = acc_ + Iw_;
    else
      acc_ = acc_ + 0.5 * Iw_;
  }
  I_new_ = Iw_;
  I_mean_ = acc_ / static_cast<double>(ns);
  vmean_ = vsum_ / static_cast<double>(ns);
}

void ClosedLoop::log_row(double t, bool have_el) {
  const long li = li_;
  const KKTStep& st = plant_.last_kkt();
  const CurrentLoop& loop = ctrl_.loop;
  log_.t[li] = t;
  copy_row(log_.q + li * n_, q_);
  copy_row(log_.v + li * n_, v_);
  copy_row(log_.I + li * m_, I_);
  double* vo = log_.voltage + li * m_;
  if (have_el) {
    copy_row(vo, vmean_);
  } else {  // Plant.applied_voltage(cmd, I)
    ctrl_.loop.voltage(I_, volt_);
    for (Index i = 0; i < m_; ++i)
      vo[i] = mot_.v_max.size() ? std::min(std::max(volt_[i], -mot_.v_max[i]), mot_.v_max[i])
                                : volt_[i];
  }
  log_.saturated[li] = have_el ? sat_ : false;
  double* ir = log_.I_ref + li * m_;
  for (Index i = 0; i < m_; ++i) ir[i] = loop.kind == LoopKind::Voltage ? kNaN : loop.I_ref[i];
  double* ta = log_.tau + li * m_;
  for (Index i = 0; i < m_; ++i) ta[i] = GrKN_[i] * I_[i];
  copy_row(log_.lambda_h + li * k_h_, st.lambda_h);
  for (Index i = 0; i < k_h_; ++i) log_.lambda_d[li * k_h_ + i] = tab_.lambda_d[ref_row_ * k_h_ + i];
  for (Index i = 0; i < nz_; ++i) {
    log_.zeta[li * nz_ + i] = q_[plant_zeta_[i]];
    log_.zeta_d[li * nz_ + i] = tab_.zeta[ref_row_ * nz_ + i];
    log_.zeta_dot_d[li * nz_ + i] = tab_.zeta_dot[ref_row_ * nz_ + i];
  }
  copy_row(log_.h + li * k_h_, st.h);
  copy_row(log_.Av + li * l_, st.Av);
  copy_row(log_.Jv + li * k_h_, st.Jv);
  if (k_h_) {
    const Eigen::Vector3d c = plant_.contact_position(0);
    for (int i = 0; i < 3; ++i) log_.contact_point[li * 3 + i] = c[i];
  } else {
    for (int i = 0; i < 3; ++i) log_.contact_point[li * 3 + i] = kNaN;
  }
  const Diagnostics& d = ctrl_.diag;
  if (log_.e_zeta) copy_row(log_.e_zeta + li * nz_, d.e_zeta);
  if (log_.e_lambda) copy_row(log_.e_lambda + li * k_h_, d.e_lambda);
  if (log_.u_a) copy_row(log_.u_a + li * nz_, d.u_a);
  if (log_.u_b) copy_row(log_.u_b + li * k_h_, d.u_b);
  if (log_.r) {
    if (d.has_r)
      copy_row(log_.r + li * nz_, d.r);
    else
      for (Index i = 0; i < nz_; ++i) log_.r[li * nz_ + i] = kNaN;
  }
  if (log_.I_d) copy_row(log_.I_d + li * m_, d.I_d);
  if (log_.delta) log_.delta[li] = d.delta;
  li_ = li + 1;
}

void ClosedLoop::fault_residual(double t, const char* name, double worst) {
  fault_.set = true;
  fault_.time = t;
  fault_.signal = std::string("constraint residual ") + name;
  fault_.value = worst;
  fault_.bound = set_.residual_bound;
  fault_.has_bound = true;
}

// row k of a disturbance table (dist or dist_next) as the generalized force d (n) [N, N m]
// in dist_, its terms added into their coordinates; nullptr when the run has none
const VectorXd* ClosedLoop::disturbance(const double* table, long k) {
  if (!nd_) return nullptr;
  dist_.setZero();
  for (Index c = 0; c < nd_; ++c) dist_[tab_.dist_index[c]] += table[k * nd_ + c];
  return &dist_;
}

long ClosedLoop::advance(long k_end) {
  if (!started_) throw std::logic_error("ClosedLoop.advance before start()");
  if (!log_.t) throw std::logic_error("ClosedLoop.advance before set_logs()");
  const double dt = set_.dt_sim;
  const long n = set_.n_steps;
  const int ce = set_.control_every;
  const double a = set_.baumgarte;
  while (k_ < k_end && !done_) {
    const long k = k_;
    const double t = static_cast<double>(k) * dt;
    // st = plant.step(q, v, I, t, project=True); v = st.v
    tau_ = GrKN_.cwiseProduct(I_);
    const KKTStep& st = plant_.kkt_projected(q_, v_, tau_, disturbance(tab_.dist, k), a);
    v_ = st.v;
    // the controller every ce steps, its command checked (check_command)
    if (k % ce == 0) {
      ref_row_ = k / ce;
      const ReferenceRow row{tab_.zeta + ref_row_ * nz_, tab_.zeta_dot + ref_row_ * nz_,
                             tab_.zeta_ddot + ref_row_ * nz_,
                             k_h_ ? tab_.lambda_d + ref_row_ * k_h_ : nullptr};
      const Terms& tm = nominal_.evaluate_control(q_, v_, needs_, shared_ ? &st : nullptr);
      ctrl_.update(t, q_, v_, I_, st.lambda_h, row, tm);
      ctrl_.loop.voltage(I_, volt_);
      if (!volt_.allFinite()) {
        std::ostringstream s;
        s.precision(17);
        s << label_ << " returned non-finite voltages [";
        for (Index i = 0; i < m_; ++i) s << (i ? ", " : "") << volt_[i];
        s << "] [V]";
        throw ControllerError(s.str());
      }
      if (!have_cmd_) {
        loop_name_ = ctrl_.loop.type_name();
        have_cmd_ = true;
      }
    }
    // faults: non-finite state, or a constraint residual past its bound
    bool bad = false;
    if (!q_.allFinite() || !v_.allFinite() || !I_.allFinite() || !st.qdd.allFinite()) {
      fault_.set = true;
      fault_.time = t;
      fault_.signal = !q_.allFinite() ? "q" : !v_.allFinite() ? "v" : !I_.allFinite() ? "I" : "qdd";
      fault_.value = kNaN;
      fault_.has_bound = false;
      bad = true;
    } else {
      double w;
      if ((w = max_abs(st.h)) > set_.residual_bound) {
        fault_residual(t, "h", w);
        bad = true;
      } else if ((w = max_abs(st.Av)) > set_.residual_bound) {
        fault_residual(t, "A v", w);
        bad = true;
      } else if ((w = max_abs(st.Jv)) > set_.residual_bound) {
        fault_residual(t, "J v", w);
        bad = true;
      }
    }
    // the electrics over the coming step
    bool have_el = false;
    if (!bad && k < n) {
      try {
        electrical_advance();
        have_el = true;
      } catch (const CurrentLoopError& e) {
        fault_.set = true;
        fault_.time = t;
        fault_.signal = std::string("current loop (") + e.what() + ")";
        fault_.value = kNaN;
        fault_.has_bound = false;
        bad = true;
      }
    }
    if ((k % set_.log_every == 0 || bad) && li_ < log_.n_log) log_row(t, have_el);
    if (bad || k == n) {
      done_ = true;
      return k_;
    }
    if (sat_) ++sat_count_;
    // the mechanics with the step's mean current: a1 = qdd + dqdd(I_mean - I)
    dI_ = I_mean_ - I_;
    tau_ = GrKN_.cwiseProduct(dI_);
    plant_.acceleration_change(tau_, a1_);
    a1_ = st.qdd + a1_;
    const bool heun = set_.integrator == Integrator::Heun ||
                      (set_.integrator == Integrator::AB2 && !have_prev_);
    if (heun) {
      qp_ = q_ + dt * v_;
      vp_ = v_ + dt * a1_;
      tau_ = GrKN_.cwiseProduct(I_mean_);
      const KKTStep& s2 = plant_.kkt(qp_, vp_, tau_, disturbance(tab_.dist_next, k), a);
      if (set_.integrator == Integrator::AB2) {
        v_prev_ = v_;
        a1_prev_ = a1_;
        have_prev_ = true;
      }
      q_ = q_ + (0.5 * dt) * (v_ + vp_);
      v_ = v_ + (0.5 * dt) * (a1_ + s2.qdd);
    } else if (set_.integrator == Integrator::Euler) {
      v_ = v_ + dt * a1_;
      q_ = q_ + dt * v_;
    } else {  // AB2
      qd_ = v_;
      q_ = q_ + dt * (1.5 * v_ - 0.5 * v_prev_);
      v_ = v_ + dt * (1.5 * a1_ - 0.5 * a1_prev_);
      v_prev_ = qd_;
      a1_prev_ = a1_;
    }
    I_ = I_new_;
    k_ = k + 1;
  }
  return k_;
}

double ClosedLoop::pinocchio_floor(long count) {
  if (count < 1) throw std::invalid_argument("count must be >= 1");
  const bool second = set_.integrator == Integrator::Heun;
  auto t0 = std::chrono::steady_clock::now();
  for (long i = 0; i < count; ++i) {
    plant_.pinocchio_calls(q_, v_, 2);
    if (i % set_.control_every == 0) {
      if (!shared_)
        nominal_.pinocchio_calls(q_, v_, 3, needs_);
      else if (needs_ & kNeedGravity)
        nominal_.pinocchio_calls(q_, v_, 4);
    }
    if (second) plant_.pinocchio_calls(q_, v_, 1);
  }
  auto t1 = std::chrono::steady_clock::now();
  return std::chrono::duration<double>(t1 - t0).count() / static_cast<double>(count);
}

}  // namespace mobman
