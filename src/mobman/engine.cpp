// mobman::ClosedLoop: simulate() of mobman_pin/sim/loop.py in C++; the comments name the
// Python lines each block mirrors.
#include "mobman/engine.hpp"
#include "mobman/profile.hpp"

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
  loop_ = &ctrl_.loop;
  ext_loop_.resize(m_);
  ext_I_ref_.setZero(m_);
  per_v_.setZero(m_);
  fig_.reset(m_);
  led_.reset(m_);
  GrKN_ = mot_.G_r.cwiseProduct(mot_.K_N);  // Plant.torque_per_current
  for (VectorXd* x : {&tau_, &omega_, &emf_, &Iw_, &Inew_, &I_new_, &I_mean_, &vsum_,
                      &volt_, &vmean_, &dI_, &I_, &intI_, &ein_, &er_})
    x->setZero(m_);
  for (VectorXd* x : {&dist_, &a1_, &a2_, &qp_, &vp_, &v_prev_, &a1_prev_, &qd_, &q_, &v_,
                      &q_start_})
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
  stage_ = 0;
  wait_ = Wait::None;
  bad_ = have_el_ = py_loop_ = meas_fault_ = false;
  fig_.reset(m_);
  track_peaks(0.0, VectorXd(), I_);
  if (contact_) contact_->reset();
  if (sensors_) sensors_->reset();
  proj_now_ = false;
  {
    // electrical_advance's substep exponentials (the same expressions as step_exact's), once
    // a run: they depend only on the substep, L_a and R_a
    const double hs = set_.dt_sim / set_.substeps;
    ex_tau_.resize(m_); ex_em1_.resize(m_); ex_em2_.resize(m_); ex_e_.resize(m_);
    for (Index i = 0; i < m_; ++i) {
      const double R = mot_.R_a[i], L = mot_.L_a[i];
      const double ah = (hs / L) * R;
      ex_tau_[i] = L / R;
      ex_em1_[i] = std::expm1(-ah);
      ex_em2_[i] = std::expm1(-2.0 * ah);
      ex_e_[i] = std::exp(-ah);
    }
  }
  started_ = true;
}

void ClosedLoop::set_external(bool on) {
  if (started_ && k_ > 0) throw std::logic_error("set_external before the run starts");
  external_ = on;
  loop_ = on ? &ext_loop_ : &ctrl_.loop;
  needs_ = on ? 0 : ctrl_.needs();
}

void ClosedLoop::set_contact(const ContactParams& params) {
  if (started_ && k_ > 0) throw std::logic_error("set_contact before the run starts");
  contact_ = std::make_unique<ContactStepper>(plant_, params);
}

void ClosedLoop::set_sensors(const SensorSpec& spec, const SensorNoise& noise) {
  if (started_ && k_ > 0) throw std::logic_error("set_sensors before the run starts");
  auto s = std::make_unique<SensorSuite>();
  s->spec = spec;
  s->noise = noise;
  const long need = set_.n_steps / set_.control_every + 1;
  auto check = [&](bool draws, const double* table, const char* what) {
    if (draws && (!table || noise.n_rows < need))
      throw std::invalid_argument(std::string("set_sensors: the ") + what + " noise table needs " +
                                  std::to_string(need) + " rows (one per control instant)");
  };
  check(spec.encoders && spec.enc_noise, noise.enc, "encoders");
  check(spec.velocity && !spec.vel_differentiated && spec.vel_std > 0, noise.vel, "velocity");
  check(spec.force && spec.f_std > 0, noise.force, "force");
  check(spec.current && spec.c_std > 0, noise.cur, "current");
  s->configure(n_, m_, k_h_);
  v_hat_.setZero(n_);
  sensors_ = std::move(s);
}

bool ClosedLoop::set_command(LoopKind kind, const VecRef& v_ff, const VecRef& I_ref,
                             const VecRef& K, const VecRef& K_i, const VecRef& z,
                             const VecRef& mu, double delta, const std::string& name) {
  if (wait_ != Wait::Command) throw std::logic_error("set_command: the loop is not waiting for a command");
  // an m-vector, or one value for every motor
  auto need = [&](const VecRef& x, const char* what, VectorXd& out) {
    if (x.size() == m_) {
      out = x;
    } else if (x.size() == 1) {
      out.setConstant(m_, x[0]);
    } else {
      std::ostringstream s;
      s << "set_command: " << what << " needs " << m_ << " values (or one), got " << x.size();
      throw std::invalid_argument(s.str());
    }
  };
  CurrentLoop& L = ext_loop_;
  L.kind = kind;
  need(v_ff, "v_ff", L.v_ff);
  if (kind != LoopKind::Voltage) {
    need(I_ref, "I_ref", L.I_ref);
    need(K, "K", L.K);
  }
  if (kind == LoopKind::PI) {
    need(K_i, "K_i", L.K_i);
    need(z, "z", L.z);
    L.any_Ki = (L.K_i.array() != 0.0).any();
  }
  if (kind == LoopKind::Robust) {
    if (mu.size() > 3) throw std::invalid_argument("set_command: at most 3 robust bounds mu");
    L.r = static_cast<int>(mu.size());
    for (int i = 0; i < L.r; ++i) L.mu[i] = mu[i];
    L.delta = delta;
  } else {
    L.r = 0;
  }
  L.s_prev = -1.0;
  L.voltage(I_, volt_);
  if (!volt_.allFinite()) return false;  // the caller raises check_command's error
  py_loop_ = false;
  loop_ = &ext_loop_;
  new_period();
  if (!have_cmd_) {
    ext_loop_name_ = name;
    loop_name_ = ext_loop_name_.c_str();
    have_cmd_ = true;
  }
  wait_ = Wait::None;
  return true;
}

void ClosedLoop::set_external_loop(const VecRef& I_ref, const std::string& name) {
  if (wait_ != Wait::Command) throw std::logic_error("set_external_loop: the loop is not waiting for a command");
  if (I_ref.size() != m_) throw std::invalid_argument("set_external_loop: I_ref needs one value per motor");
  ext_I_ref_ = I_ref;
  py_loop_ = true;
  loop_ = &ext_loop_;
  new_period();
  if (!have_cmd_) {
    ext_loop_name_ = name;
    loop_name_ = ext_loop_name_.c_str();
    have_cmd_ = true;
  }
  wait_ = Wait::None;
}

void ClosedLoop::set_electrics(const VecRef& I_new, const VecRef& I_mean, const VecRef& v_mean,
                               bool sat, const VecRef& v_abs_peak, const VecRef& I_abs_peak,
                               const VecRef& energy) {
  if (wait_ != Wait::Electrics) throw std::logic_error("set_electrics: the loop is not waiting for the electrics");
  if (I_new.size() != m_ || I_mean.size() != m_ || v_mean.size() != m_ ||
      v_abs_peak.size() != m_ || I_abs_peak.size() != m_)
    throw std::invalid_argument("set_electrics: every vector needs one value per motor");
  if (energy.size() != 4 * m_)
    throw std::invalid_argument("set_electrics: energy needs 4 rows of one value per motor");
  I_new_ = I_new;
  I_mean_ = I_mean;
  vmean_ = v_mean;
  sat_ = sat;
  const double t = static_cast<double>(k_) * set_.dt_sim;
  track_peaks(t, v_abs_peak, I_abs_peak);
  led_.input += energy.segment(0, m_);
  led_.resistive += energy.segment(m_, m_);
  led_.magnetic += energy.segment(2 * m_, m_);
  led_.back_emf += energy.segment(3 * m_, m_);
  have_el_ = true;
  wait_ = Wait::None;
}

void ClosedLoop::fail_electrics(const std::string& message) {
  if (wait_ != Wait::Electrics) throw std::logic_error("fail_electrics: the loop is not waiting for the electrics");
  fault_.set = true;
  fault_.time = static_cast<double>(k_) * set_.dt_sim;
  fault_.signal = "current loop (" + message + ")";
  fault_.value = kNaN;
  fault_.has_bound = false;
  bad_ = true;
  have_el_ = false;
  wait_ = Wait::None;
}

// the running peaks: |volt| (empty: none) and |I| at time t [s]
void ClosedLoop::track_peaks(double t, const VectorXd& volt, const VectorXd& I) {
  for (Index i = 0; i < volt.size(); ++i) {
    const double a = std::abs(volt[i]);
    if (a > fig_.v_peak[i]) { fig_.v_peak[i] = a; fig_.v_peak_t[i] = t; }
  }
  for (Index i = 0; i < I.size(); ++i) {
    const double a = std::abs(I[i]);
    if (a > fig_.I_peak[i]) { fig_.I_peak[i] = a; fig_.I_peak_t[i] = t; }
  }
}

// Plant.electrical_advance(I, loop, v, dt_sim): at each substep the loop's voltage at the
// backward-Euler solution (clipped), held with the back-EMF, and the current advanced exactly
// (MotorParameters.step_exact) with its closed-form integrals; the ledger takes the step's
// energies
void ClosedLoop::electrical_advance() {
  ProfScope prof_(kProfElectrics);
  const int ns = set_.substeps;
  const double hs = set_.dt_sim / ns;
  for (Index i = 0; i < m_; ++i) omega_[i] = mot_.G_r[i] * v_[motor_v_index_[i]];
  emf_ = mot_.K_e.cwiseProduct(omega_);
  intI_.setZero();
  ein_.setZero();
  er_.setZero();
  vsum_.setZero();
  sat_ = false;
  Iw_ = I_;
  const bool limit = mot_.v_max.size() > 0;
  CurrentLoop& loop = *loop_;
  const double t0 = static_cast<double>(k_) * set_.dt_sim;
  for (int s = 0; s < ns; ++s) {
    loop.implicit_step(Iw_, emf_, mot_.L_a, mot_.R_a, mot_.v_max, hs, Inew_);
    loop.voltage(Inew_, volt_);
    if (limit) {
      bool clipped = false;
      for (Index i = 0; i < m_; ++i) clipped |= std::abs(volt_[i]) > mot_.v_max[i];
      if (clipped) {
        sat_ = true;
        for (Index i = 0; i < m_; ++i)
          volt_[i] = std::min(std::max(volt_[i], -mot_.v_max[i]), mot_.v_max[i]);
      }
    }
    // MotorParameters.step_exact(I, volt, omega, hs)
    for (Index i = 0; i < m_; ++i) {
      const double R = mot_.R_a[i];
      const double I_inf = (volt_[i] - mot_.K_e[i] * omega_[i]) / R;
      const double tau = ex_tau_[i];
      const double em1 = ex_em1_[i];
      const double em2 = ex_em2_[i];
      const double D = Iw_[i] - I_inf;
      Inew_[i] = Iw_[i] * ex_e_[i] - I_inf * em1;
      const double int_I = I_inf * hs - D * tau * em1;
      const double int_I2 = I_inf * I_inf * hs - 2.0 * I_inf * D * tau * em1 - D * D * (0.5 * tau) * em2;
      intI_[i] = intI_[i] + int_I;
      ein_[i] = ein_[i] + volt_[i] * int_I;
      er_[i] = er_[i] + R * int_I2;
    }
    vsum_ += volt_;
    track_peaks(t0, volt_, Inew_);  // the step that starts at t0
    Iw_ = Inew_;
  }
  I_new_ = Iw_;
  I_mean_ = intI_ / set_.dt_sim;
  vmean_ = vsum_ / static_cast<double>(ns);
  led_.input += ein_;
  led_.resistive += er_;
  for (Index i = 0; i < m_; ++i) {
    led_.magnetic[i] += 0.5 * mot_.L_a[i] * (I_new_[i] * I_new_[i] - I_[i] * I_[i]);
    led_.back_emf[i] += emf_[i] * intI_[i];
  }
}

void ClosedLoop::log_row(double t, bool have_el) {
  ProfScope prof_(kProfLog);
  const long li = li_;
  const CurrentLoop& loop = *loop_;
  log_.t[li] = t;
  copy_row(log_.q + li * n_, q_);
  copy_row(log_.v + li * n_, v_);
  copy_row(log_.I + li * m_, I_);
  double* vo = log_.voltage + li * m_;
  if (have_el) {
    copy_row(vo, vmean_);
  } else {  // no step follows (the last row, a fault): no voltage was applied after t
    for (Index i = 0; i < m_; ++i) vo[i] = kNaN;
  }
  log_.saturated[li] = have_el ? sat_ : false;
  double* ir = log_.I_ref + li * m_;
  if (!have_cmd_)  // no update yet (a fault at the first control instant)
    for (Index i = 0; i < m_; ++i) ir[i] = kNaN;
  else if (py_loop_)
    copy_row(ir, ext_I_ref_);
  else
    for (Index i = 0; i < m_; ++i) ir[i] = loop.kind == LoopKind::Voltage ? kNaN : loop.I_ref[i];
  double* ta = log_.tau + li * m_;
  for (Index i = 0; i < m_; ++i) ta[i] = GrKN_[i] * I_[i];
  copy_row(log_.lambda_h + li * k_h_, *sv_lambda_);
  for (Index i = 0; i < k_h_; ++i) log_.lambda_d[li * k_h_ + i] = tab_.lambda_d[ref_row_ * k_h_ + i];
  for (Index i = 0; i < nz_; ++i) {
    log_.zeta[li * nz_ + i] = q_[plant_zeta_[i]];
    log_.zeta_d[li * nz_ + i] = tab_.zeta[ref_row_ * nz_ + i];
    log_.zeta_dot_d[li * nz_ + i] = tab_.zeta_dot[ref_row_ * nz_ + i];
  }
  copy_row(log_.h + li * k_h_, *sv_h_);
  copy_row(log_.Av + li * l_, *sv_Av_);
  copy_row(log_.Jv + li * k_h_, *sv_Jv_);
  if (contact_) {
    for (int i = 0; i < 3; ++i) log_.contact_point[li * 3 + i] = sv_point_[i];
  } else if (k_h_) {
    const Eigen::Vector3d c = plant_.contact_position(0);
    for (int i = 0; i < 3; ++i) log_.contact_point[li * 3 + i] = c[i];
  } else {
    for (int i = 0; i < 3; ++i) log_.contact_point[li * 3 + i] = kNaN;
  }
  if (contact_ && sv_cs_) {
    if (log_.in_contact) log_.in_contact[li] = sv_cs_->in_contact;
    if (log_.friction_force)
      for (int i = 0; i < 3; ++i) log_.friction_force[li * 3 + i] = sv_cs_->friction_force[i];
    if (log_.friction_power) log_.friction_power[li] = sv_cs_->friction_power;
  }
  if (sensors_) {
    if (log_.q_meas) copy_row(log_.q_meas + li * n_, sensors_->q_m);
    if (log_.v_meas) copy_row(log_.v_meas + li * n_, sensors_->v_m);
    if (log_.I_meas) copy_row(log_.I_meas + li * m_, sensors_->I_m);
    if (log_.lambda_meas) copy_row(log_.lambda_meas + li * k_h_, sensors_->lam_m);
  }
  // no update yet, or an external command this period: no diagnostics (the rows stay NaN)
  if (!have_cmd_ || loop_ != &ctrl_.loop) {
    li_ = li + 1;
    return;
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

// The compiled controller's update at the present control instant (t [s]), its command
// checked (non-finite voltages: ControllerError); needs: the terms it reads (kNeed* bits).
void ClosedLoop::controller_update(double t, int needs) {
  const ReferenceRow row{tab_.zeta + ref_row_ * nz_, tab_.zeta_dot + ref_row_ * nz_,
                         tab_.zeta_ddot + ref_row_ * nz_,
                         k_h_ ? tab_.lambda_d + ref_row_ * k_h_ : nullptr};
  const VectorXd& qm = meas_q();
  const Terms* tm;
  if (projects()) {
    // measured q, v (encoders, velocity, pose): the laws take v_hat = H(q_m) L(q_m) zeta_dot_m
    // (docs/deviations.md), which is on the velocity constraints at q_m: the on-manifold
    // products hold there
    tm = &nominal_.evaluate_control(qm, sensors_->v_m, needs, nullptr, true);
    v_hat_ = tm->v;
  } else if (!sv_in_contact_) {
    // a separated tool (J v != 0): every term at the state, CG1 as ModelTerms gives it
    // (Cbar zeta_dot + G1)
    tm = &nominal_.evaluate(qm, meas_v());
  } else {
    tm = &nominal_.evaluate_control(qm, meas_v(), needs, shared_ && !contact_ ? sv_stp_ : nullptr);
  }
  const VectorXd& vm = meas_v();
  ProfScope prof_(kProfLaw);
  ctrl_.update(t, qm, vm, meas_I(), meas_lambda(), row, *tm);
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

void ClosedLoop::use_controller() {
  if (wait_ != Wait::Command) throw std::logic_error("use_controller: the loop is not waiting for a command");
  controller_update(static_cast<double>(k_) * set_.dt_sim, ctrl_.needs());
  loop_ = &ctrl_.loop;
  py_loop_ = false;
  new_period();
  wait_ = Wait::None;
}

void ClosedLoop::set_state(const VecRef& q, const VecRef& v, const VecRef& I) {
  if (wait_ != Wait::Command) throw std::logic_error("set_state: the loop is not waiting for a command");
  if (q.size() != n_ || v.size() != n_ || I.size() != m_)
    throw std::invalid_argument("set_state: q, v need nv entries and I one per motor");
  q_ = q;
  v_ = v;
  I_ = I;
  have_prev_ = false;  // AB2 restarts with a Heun step
  stage_ = 0;          // step k again from its start: the plant's step, the measurement
  wait_ = Wait::None;
}

long ClosedLoop::advance(long k_end) {
  if (!started_) throw std::logic_error("ClosedLoop.advance before start()");
  if (!log_.t) throw std::logic_error("ClosedLoop.advance before set_logs()");
  if (wait_ != Wait::None)
    throw std::logic_error(wait_ == Wait::Command
                               ? "ClosedLoop.advance while waiting for a command (set_command)"
                               : "ClosedLoop.advance while waiting for the electrics (set_electrics)");
  const double dt = set_.dt_sim;
  const long n = set_.n_steps;
  const int ce = set_.control_every;
  const double a = set_.baumgarte;
  // the step profile (profile.hpp): the time outside every scope is the rest's, the steps
  // counted when advance returns
  struct ProfRun {
    const long& k;
    long k0;
    bool on;
    explicit ProfRun(const long& k_ref) : k(k_ref), k0(k_ref), on(step_profile().on) {
      if (on) {
        step_profile().cur = kProfRest;
        step_profile().last = StepProfile::Clock::now();
      }
    }
    ~ProfRun() {
      if (!on) return;
      step_profile().enter(kProfRest);
      step_profile().steps += k - k0;
    }
  } prof_run(k_);
  while (k_ < k_end && !done_) {
    const long k = k_;
    const double t = static_cast<double>(k) * dt;
    if (stage_ == 0) {
      // st = plant.step(q, v, I, t, project=True); v = st.v (the contact stepper's step with
      // a contact model; an impact moves q and restarts AB2)
      tau_ = GrKN_.cwiseProduct(I_);
      const VectorXd* d0 = disturbance(tab_.dist, k);
      const KKTStep* stp = nullptr;
      if (contact_) {
        const ContactStep& cs = [&]() -> const ContactStep& {
          ProfScope prof_(kProfContact);
          return contact_->step(q_, v_, tau_, d0, a, t, true);
        }();
        if (cs.switched) {
          q_ = cs.q;
          have_prev_ = false;
        }
        v_ = cs.v;
        sv_cs_ = &cs;
        sv_qdd_ = &cs.qdd; sv_lambda_ = &cs.lambda_h; sv_h_ = &cs.h; sv_Av_ = &cs.Av;
        sv_Jv_ = &cs.Jv;
        sv_in_contact_ = cs.in_contact;
        sv_point_ = cs.contact_point;
      } else {
        const KKTStep& st = plant_.kkt_projected(q_, v_, tau_, d0, a);
        v_ = st.v;
        stp = &st;
        sv_qdd_ = &st.qdd; sv_lambda_ = &st.lambda_h; sv_h_ = &st.h; sv_Av_ = &st.Av;
        sv_Jv_ = &st.Jv;
        sv_in_contact_ = true;
      }
      // the controller every ce steps, its command checked (check_command); not with a
      // non-finite state (the plant diverged: stage 1 says so) or a non-finite measurement
      // from a finite state (the sensor's doing: a fault naming it, sim/faults.py)
      meas_fault_ = false;
      const bool state_ok = q_.allFinite() && v_.allFinite() && I_.allFinite() &&
                            sv_qdd_->allFinite();
      state_ok_ = state_ok;  // stage 1's check (q, v, I and qdd do not change until then)
      if (k % ce == 0) ref_row_ = k / ce;  // the reference of this instant (logged)
      if (k % ce == 0 && state_ok && sensors_) {
        {
          ProfScope prof_(kProfSensors);
          sensors_->measure(ref_row_, q_, v_, I_, *sv_lambda_);
        }
        // the laws take v_hat = H L zeta_dot at q_m when the sensors moved q or v (an exact
        // measurement keeps the ideal path: sensors.py's SensorSuite.estimate)
        proj_now_ = sensors_->moves_state() && !(sensors_->q_m == q_ && sensors_->v_m == v_);
        const std::pair<const char*, const VectorXd*> measured[] = {
            {"q", &sensors_->q_m}, {"v", &sensors_->v_m}, {"I", &sensors_->I_m},
            {"lambda_h", &sensors_->lam_m}};
        for (const auto& [name, x] : measured) {
          if (x->allFinite()) continue;
          Index i = 0;
          while (std::isfinite((*x)[i])) ++i;
          fault_.set = true;
          fault_.time = t;
          fault_.signal = std::string("measurement ") + name;  // sim/compiled.py words it
          fault_.value = (*x)[i];
          fault_.has_bound = false;
          meas_fault_ = true;
          break;
        }
      }
      if (k % ce == 0 && state_ok && !meas_fault_) {
        sv_stp_ = stp;
        if (external_) {  // the caller's command (or use_controller()): wait for it
          if (projects()) nominal_.velocity_from_measured(sensors_->q_m, sensors_->v_m, v_hat_);
          stage_ = 1;
          wait_ = Wait::Command;
          return k_;
        }
        controller_update(t, needs_);
      }
      stage_ = 1;
    }
    if (stage_ == 1) {
      // faults: a sensor's non-finite measurement (set above), a non-finite state, or a
      // constraint residual past its bound
      bad_ = meas_fault_;
      if (bad_) {
      } else if (!state_ok_) {
        fault_.set = true;
        fault_.time = t;
        fault_.signal = !q_.allFinite() ? "q" : !v_.allFinite() ? "v" : !I_.allFinite() ? "I" : "qdd";
        fault_.value = kNaN;
        fault_.has_bound = false;
        bad_ = true;
      } else {
        // a separated tool (unilateral contact) has a gap and a normal velocity
        const double wh = sv_in_contact_ ? max_abs(*sv_h_) : 0.0;
        const double wa = max_abs(*sv_Av_);
        const double wj = sv_in_contact_ ? max_abs(*sv_Jv_) : 0.0;
        if (wh > fig_.h_max) { fig_.h_max = wh; fig_.h_max_t = t; }
        if (wa > fig_.Av_max) { fig_.Av_max = wa; fig_.Av_max_t = t; }
        if (wj > fig_.Jv_max) { fig_.Jv_max = wj; fig_.Jv_max_t = t; }
        if (wh > set_.residual_bound) {
          fault_residual(t, "h", wh);
          bad_ = true;
        } else if (wa > set_.residual_bound) {
          fault_residual(t, "A v", wa);
          bad_ = true;
        } else if (wj > set_.residual_bound) {
          fault_residual(t, "J v", wj);
          bad_ = true;
        }
      }
      // the electrics over the coming step
      have_el_ = false;
      stage_ = 2;
      if (!bad_ && k < n) {
        if (py_loop_) {  // the caller's own current loop: it computes the electrics
          wait_ = Wait::Electrics;
          return k_;
        }
        try {
          electrical_advance();
          have_el_ = true;
        } catch (const CurrentLoopError& e) {
          fault_.set = true;
          fault_.time = t;
          fault_.signal = std::string("current loop (") + e.what() + ")";
          fault_.value = kNaN;
          fault_.has_bound = false;
          bad_ = true;
        }
      }
    }
    // stage 2: the log row, the end, the mechanics
    stage_ = 0;
    const bool bad = bad_;
    // the logged signals' peaks over every step: the step's mean voltage and its current
    for (Index i = 0; i < m_; ++i) {
      const double ai = std::abs(I_[i]);
      if (ai > fig_.Is_peak[i]) { fig_.Is_peak[i] = ai; fig_.Is_peak_t[i] = t; }
      if (!have_el_) continue;
      const double av = std::abs(vmean_[i]);
      if (av > fig_.vs_peak[i]) { fig_.vs_peak[i] = av; fig_.vs_peak_t[i] = t; }
    }
    if ((k % set_.log_every == 0 || bad) && li_ < log_.n_log) log_row(t, have_el_);
    if (have_el_) {  // the period's mean applied voltage (Simulation.step)
      per_v_ += vmean_;
      ++per_n_;
    }
    if (bad || k == n) {
      done_ = true;
      return k_;
    }
    if (sat_) ++sat_count_;
    // the mechanics with the step's mean current: a1 = qdd + dqdd(I_mean - I)
    dI_ = I_mean_ - I_;
    tau_ = GrKN_.cwiseProduct(dI_);
    if (contact_)
      contact_->acceleration_change(tau_, a1_);  // exact with friction
    else
      plant_.acceleration_change(tau_, a1_);
    a1_ = *sv_qdd_ + a1_;
    q_start_ = q_;
    const bool heun = set_.integrator == Integrator::Heun ||
                      (set_.integrator == Integrator::AB2 && !have_prev_);
    if (heun) {
      qp_ = q_ + dt * v_;
      vp_ = v_ + dt * a1_;
      tau_ = GrKN_.cwiseProduct(I_mean_);
      const VectorXd& a2 =
          contact_ ? [&]() -> const VectorXd& {
            ProfScope prof_(kProfContact);
            return contact_->predict(qp_, vp_, tau_, disturbance(tab_.dist_next, k), a, t + dt, false).qdd;
          }()
                   : plant_.kkt(qp_, vp_, tau_, disturbance(tab_.dist_next, k), a).qdd;
      if (set_.integrator == Integrator::AB2) {
        v_prev_ = v_;
        a1_prev_ = a1_;
        have_prev_ = true;
      }
      q_ = q_ + (0.5 * dt) * (v_ + vp_);
      v_ = v_ + (0.5 * dt) * (a1_ + a2);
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
    // the mechanics' work over the step (mobman_pin/sim/signals.py EnergyLedger.mechanics)
    {
      double wm = 0.0;
      for (Index i = 0; i < m_; ++i) {
        const int j = motor_v_index_[i];
        wm += GrKN_[i] * I_mean_[i] * (q_[j] - q_start_[j]);
      }
      led_.motor_work += wm;
      if (nd_) {
        double wd = 0.0;
        for (Index c = 0; c < nd_; ++c) {
          const int j = tab_.dist_index[c];
          wd += 0.5 * (tab_.dist[k * nd_ + c] + tab_.dist_next[k * nd_ + c]) * (q_[j] - q_start_[j]);
        }
        led_.disturbance_work += -wd;
      }
      if (contact_ && sv_cs_) led_.friction_work += dt * sv_cs_->friction_power;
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
