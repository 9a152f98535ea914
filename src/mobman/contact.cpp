// Implementation of mobman::ContactStepper; the operations, their order and the branches follow
// mobman_pin/plant/contact.py (ContactStepper._step, _contact_step, _friction, _free_step,
// _close_gap, predict; RealStep.acceleration_change).
#include "mobman/contact.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>

namespace mobman {

namespace {

std::string problem_message(double mu, double den) {
  // the Python's f"{mu:g}" and f"{den:.3g}"
  char a[64], b[64];
  std::snprintf(a, sizeof a, "%g", mu);
  std::snprintf(b, sizeof b, "%.3g", den);
  return std::string("contact friction mu = ") + a +
         " makes the contact problem ill-posed here (1 - mu dlambda = " + b +
         ", at most 0.1: Painleve's paradox); reduce [contact.friction] mu";
}

void size_step(ContactStep& s, Index n, Index l, Index k) {
  s.q.setZero(n);
  s.v.setZero(n);
  s.qdd.setZero(n);
  s.lambda_n.setZero(l);
  s.lambda_h.setZero(k);
  s.h.setZero(k);
  s.Av.setZero(l);
  s.Jv.setZero(k);
}

}  // namespace

ContactProblemError::ContactProblemError(double mu_, double den_)
    : std::runtime_error(problem_message(mu_, den_)), mu(mu_), den(den_) {}

ContactStepper::ContactStepper(ConstrainedModel& model, const ContactParams& params)
    : model_(model), params_(params) {
  if (model_.k() != 1)
    throw std::invalid_argument("the contact model (unilateral contact, friction) needs exactly "
                                "one PlaneContact, the model has " + std::to_string(model_.k()));
  if (!(params_.v_eps > 0.0))
    throw std::invalid_argument("contact.friction.v_eps must be > 0 m/s");
  if (!(params_.mu >= 0.0) || !(params_.viscous >= 0.0))
    throw std::invalid_argument("contact.friction mu and viscous must be >= 0");
  n_ = model_.n();
  l_ = model_.l();
  N_ = n_ + l_ + model_.k();
  size_step(step_, n_, l_, 1);
  size_step(pred_, n_, l_, 1);
  xf_.setZero(N_);
  qin_.setZero(n_);
  vin_.setZero(n_);
  vw_.setZero(n_);
  v_minus_.setZero(n_);
  v_plus_.setZero(n_);
  dv_.setZero(n_);
  rhs1_.setZero(N_);
  y1_.setZero(N_);
  Jc_.setZero(3, n_);
  rhs2_.setZero(N_, 2);
  X2_.setZero(N_, 2);
  R_.setIdentity();
  events_.reserve(1024);
}

void ContactStepper::reset() {
  in_contact_ = true;
  switched_ = false;
  has_impact_ = false;
  has_xf_ = false;
  den_ = 1.0;
  events_.clear();
}

void ContactStepper::copy_kkt(const KKTStep& s, bool in_contact, ContactStep& out) {
  out.q = s.q;
  out.v = s.v;
  out.qdd = s.qdd;
  out.lambda_n = s.lambda_n;
  if (in_contact) out.lambda_h = s.lambda_h;
  else out.lambda_h.setZero();
  out.h = s.h;
  out.Av = s.Av;
  out.Jv = s.Jv;
  out.in_contact = in_contact;
  out.friction_force.setZero();
  out.friction_power = 0.0;
  out.contact_point = model_.contact_position(0);
  out.switched = false;
  has_xf_ = false;
  den_ = 1.0;
}

// ContactStepper._contact_step
void ContactStepper::contact_step(const VectorXd& v, const VecRef& tau, const VectorXd* d,
                                  double a, bool project, ContactStep& out) {
  const KKTStep& s = project ? model_.kkt_projected(qin_, v, tau, d, a)
                             : model_.kkt(qin_, v, tau, d, a);
  copy_kkt(s, true, out);
  if (params_.friction()) friction(out);
}

// ContactStepper._friction: with the frictionless solution x0 and the responses x_f (to the
// unit-lambda friction direction, mu included) and x_b (to the viscous force),
// lambda_h = (lambda_0 + lambda_b) / (1 - s lambda_f), x = x0 + x_b + s lambda_h x_f
void ContactStepper::friction(ContactStep& out) {
  const Index n = n_, l = l_, N = N_;
  const double mu = params_.mu, b = params_.viscous;
  model_.contact_jacobian(0, Jc_, R_);
  const Eigen::Vector3d& nrm = model_.spec().contacts[0].normal;
  const Eigen::Vector3d vc = Jc_ * out.v;
  const Eigen::Vector3d vt = vc - nrm * nrm.dot(vc);
  const double speed = std::sqrt(vt.dot(vt));
  const Eigen::Vector3d u =
      speed > 0 ? Eigen::Vector3d(vt * (std::tanh(speed / params_.v_eps) / speed))
                : Eigen::Vector3d::Zero();
  rhs2_.setZero();
  const Eigen::Vector3d fu = -mu * u;
  const Eigen::Vector3d fb = -b * vt;
  rhs2_.col(0).head(n).noalias() = Jc_.transpose() * fu;
  rhs2_.col(1).head(n).noalias() = Jc_.transpose() * fb;
  model_.kkt_solve(rhs2_, X2_);
  const double lam0 = out.lambda_h[0];
  const double lam_b = X2_(N - 1, 1), lam_f = X2_(N - 1, 0);
  double sign = 1.0;
  double den = 1.0 - lam_f;
  double lam = (lam0 + lam_b) / den;
  if (lam < 0) {
    sign = -1.0;
    den = 1.0 + lam_f;
    lam = (lam0 + lam_b) / den;
  }
  // lam (1 - sign lam_f) = lam0 + lam_b holds for the sign of lam only: with lam_f > 1 neither
  // sign is consistent, and near den = 0 lam is indeterminate (Painleve's paradox)
  if (!(den > 0.1) || (lam != 0.0 && std::copysign(1.0, lam) != sign))
    throw ContactProblemError(mu, std::min(den, 1.0 - lam_f));
  xf_ = sign * X2_.col(0);
  out.qdd = out.qdd + X2_.col(1).head(n) + lam * xf_.head(n);
  out.lambda_n = out.lambda_n + X2_.col(1).segment(n, l) + lam * xf_.segment(n, l);
  out.lambda_h[0] = lam;
  has_xf_ = true;
  den_ = den;
  out.friction_force = -mu * std::abs(lam) * u - b * vt;
  out.friction_power = out.friction_force.dot(vc);
}

// ContactStepper._free_step: the wheels only
void ContactStepper::free_step(const VectorXd& v, const VecRef& tau, const VectorXd* d, double a,
                               bool project, ContactStep& out) {
  const KKTStep& s = project ? model_.kkt_free_projected(qin_, v, tau, d, a)
                             : model_.kkt_free(qin_, v, tau, d, a);
  copy_kkt(s, false, out);
}

// ContactStepper._close_gap: the M-weighted position correction dq with J dq = -h, A dq = 0
// (Newton, at most 3 iterations, to |h| < 1e-13 m), at no disturbance and no Baumgarte
void ContactStepper::close_gap(const VectorXd& v, const VecRef& tau) {
  const Index n = n_;
  for (int it = 0; it < 3; ++it) {
    const KKTStep& s = model_.kkt(qin_, v, tau, nullptr, 0.0);
    if (std::abs(s.h[0]) < 1e-13) break;
    rhs1_.setZero();
    rhs1_.tail(1) = -s.h;
    model_.kkt_solve(rhs1_, y1_);
    qin_ += y1_.head(n);
  }
}

// the separation branch's end of _step: the event, then the free step from out.v at qin_
void ContactStepper::separate(ContactStep& out, double t, const VecRef& tau, const VectorXd* d,
                              double a) {
  vw_ = out.v;
  in_contact_ = false;
  ContactEvent e;
  e.t = t;
  e.kind = ContactEvent::kSeparation;
  e.gap_m = out.h[0];
  e.lambda_h_N = out.lambda_h[0];
  e.Jv_before_m_s = e.Jv_after_m_s = e.dv_norm = e.kinetic_energy_loss_J =
      std::numeric_limits<double>::quiet_NaN();
  events_.push_back(e);
  free_step(vw_, tau, d, a, false, out);
}

void ContactStepper::step_impl(const VecRef& tau, const VectorXd* d, double a, double t,
                               bool project) {
  ContactStep& out = step_;
  if (!params_.unilateral) {
    contact_step(vin_, tau, d, a, project, out);
    return;
  }
  if (!in_contact_) {
    free_step(vin_, tau, d, a, project, out);
    if (!(out.h[0] <= 0.0 && out.Jv[0] < 0.0)) return;
    // the gap closed: inelastic impact (the contact step projects v onto Abar v = 0), and the
    // penetration removed by the M-weighted position correction
    v_minus_ = out.v;
    const double Jv_minus = out.Jv[0], gap = out.h[0];
    close_gap(v_minus_, tau);
    contact_step(v_minus_, tau, d, a, true, out);
    const MatrixXd& M = model_.mass_matrix(qin_);
    dv_ = out.v - v_minus_;
    in_contact_ = true;
    v_plus_ = out.v;
    has_impact_ = true;
    ContactEvent e;
    e.t = t;
    e.kind = ContactEvent::kImpact;
    e.gap_m = gap;
    e.Jv_before_m_s = Jv_minus;
    e.Jv_after_m_s = out.Jv[0];
    e.dv_norm = dv_.norm();
    vw_.noalias() = M * dv_;
    e.kinetic_energy_loss_J = 0.5 * dv_.dot(vw_);
    e.lambda_h_N = std::numeric_limits<double>::quiet_NaN();
    events_.push_back(e);
    if (out.lambda_h[0] >= 0.0) return;
    separate(out, t, tau, d, a);  // pulls right after the impact: separate again, from v+
    return;
  }
  contact_step(vin_, tau, d, a, project, out);
  if (out.lambda_h[0] >= 0.0) return;
  separate(out, t, tau, d, a);
}

const ContactStep& ContactStepper::step(const VecRef& q, const VecRef& v, const VecRef& tau,
                                        const VectorXd* disturbance, double baumgarte, double t,
                                        bool project) {
  if (q.size() != n_ || v.size() != n_) {
    std::ostringstream s;
    s << "q and v must have nv = " << n_ << " entries, got " << q.size() << " and " << v.size();
    throw std::invalid_argument(s.str());
  }
  qin_ = q;
  vin_ = v;
  const bool was = in_contact_;
  switched_ = false;
  step_impl(tau, disturbance, baumgarte, t, project);
  switched_ = in_contact_ != was || (!events_.empty() && events_.back().t == t);
  step_.switched = switched_;
  return step_;
}

const ContactStep& ContactStepper::predict(const VecRef& q, const VecRef& v, const VecRef& tau,
                                           const VectorXd* disturbance, double baumgarte,
                                           double /*t*/, bool project) {
  if (q.size() != n_ || v.size() != n_) {
    std::ostringstream s;
    s << "q and v must have nv = " << n_ << " entries, got " << q.size() << " and " << v.size();
    throw std::invalid_argument(s.str());
  }
  qin_ = q;
  vin_ = v;
  if (in_contact_) contact_step(vin_, tau, disturbance, baumgarte, project, pred_);
  else free_step(vin_, tau, disturbance, baumgarte, project, pred_);
  return pred_;
}

void ContactStepper::acceleration_change(const VecRef& dtau, VecOut out) {
  if (dtau.size() != model_.m() || out.size() != n_)
    throw std::invalid_argument("acceleration_change: dtau must have m entries and out nv");
  const Index n = n_;
  const Index N = model_.kkt_size();
  auto rhs = rhs1_.head(N);
  auto y = y1_.head(N);
  rhs.setZero();
  rhs.head(n).noalias() = model_.spec().B * dtau;
  model_.kkt_solve(rhs, y);
  if (!has_xf_) {
    out = y.head(n);
    return;
  }
  const double dlam = y[N - 1] / den_;
  out = y.head(n) + dlam * xf_.head(n);
}

}  // namespace mobman
