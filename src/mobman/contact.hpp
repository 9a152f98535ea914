// mobman::ContactStepper: the C++ mirror of mobman_pin/plant/contact.py (ContactStepper,
// RealStep): a surface that cannot pull (unilateral contact: separation, inelastic re-contact)
// and Coulomb plus viscous friction at the sliding contact, on a mobman::ConstrainedModel with
// exactly one plane contact (k = 1). Same operations in the same order, same signs, same
// branches as the Python reference; tests/test_compiled_contact.py checks the agreement.
//
// Units: q [m, rad], v [m/s, rad/s], tau [N m or N] (for motor currents tau = G_r K_N I),
// disturbance [N, N m] (left-hand side), baumgarte [1/s], t [s], forces [N], power [W].
//
// No heap allocation per call (the workspace is allocated by the constructor), except when an
// event is appended beyond the reserved capacity of events().
#pragma once

#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "mobman/constrained_model.hpp"

namespace mobman {

// The contact model's parameters (plant/contact.py ContactModel and FrictionSpec).
struct ContactParams {
  bool unilateral = false;  // the surface cannot pull
  double mu = 0.0;          // Coulomb coefficient [-]
  double viscous = 0.0;     // viscous coefficient b [N s/m]
  double v_eps = 1e-3;      // tanh regularization velocity [m/s] (> 0)
  bool friction() const { return mu != 0.0 || viscous != 0.0; }
};

// The frictional contact problem has no consistent solution (Painleve's paradox): with the
// step's lambda_f, den = 1 - s lambda_f <= 0.1 or no sign s of lambda_h is consistent. The
// Python mirror is mobman_pin.exceptions.ContactProblemError(mu, den); the bindings
// (bindings_contact.cpp) raise it with these two fields, and a run stops there as a divergence.
class ContactProblemError : public std::runtime_error {
 public:
  ContactProblemError(double mu, double den);
  double mu;   // the Coulomb coefficient [-]
  double den;  // min(den, 1 - lambda_f) [-] (the Python's reported value)
};

// One contact switch (plant/contact.py's event dicts; NaN where a field does not apply).
struct ContactEvent {
  enum Kind { kSeparation = 0, kImpact = 1 };
  double t = 0.0;  // [s]
  Kind kind = kSeparation;
  double gap_m = 0.0;  // h at the switch [m] (impact: the detected penetration, <= 0)
  // impact only:
  double Jv_before_m_s = 0.0;          // J v- [m/s] (< 0: approaching)
  double Jv_after_m_s = 0.0;           // J v+ [m/s] (0 to round-off)
  double dv_norm = 0.0;                // |v+ - v-| [m/s, rad/s mixed]
  double kinetic_energy_loss_J = 0.0;  // 0.5 dv^T M dv [J]
  // separation only:
  double lambda_h_N = 0.0;  // the (negative) contact force that triggered it [N]
};

// The plant at one instant with the contact model (RealStep). Sized by the constructor.
struct ContactStep {
  VectorXd q, v;        // (n) the step's state (q moved by a gap closing; v projected)
  VectorXd qdd;         // (n) [m/s^2, rad/s^2]
  VectorXd lambda_n;    // (l) [N]
  VectorXd lambda_h;    // (k = 1) [N], 0 while separated
  VectorXd h, Av, Jv;   // (1), (l), (1): the gap [m] and the velocity residuals [m/s]
  bool in_contact = true;
  Eigen::Vector3d friction_force = Eigen::Vector3d::Zero();  // world frame [N]
  double friction_power = 0.0;                               // f . v_c [W] (<= 0)
  Eigen::Vector3d contact_point = Eigen::Vector3d::Zero();   // world position [m]
  bool switched = false;  // step(): the contact state switched (a multistep restarts)
};

class ContactStepper {
 public:
  // model: the plant's ConstrainedModel (not owned; must outlive the stepper, and the stepper
  // runs its kkt functions, overwriting its KKTStep and factorization). Throws
  // std::invalid_argument unless the model has exactly one contact and v_eps > 0.
  ContactStepper(ConstrainedModel& model, const ContactParams& params);

  // ContactStepper.step: the plant at step k, the step that logs and may switch the contact
  // state (separation when lambda_h < 0; impact when the gap closes, h <= 0 with J v < 0).
  // project: project v onto the active constraints first. disturbance (n) or nullptr.
  // Throws ContactProblemError (friction), SingularKKTError (a singular KKT matrix),
  // std::invalid_argument (wrong sizes).
  const ContactStep& step(const VecRef& q, const VecRef& v, const VecRef& tau,
                          const VectorXd* disturbance, double baumgarte, double t,
                          bool project = true);
  // ContactStepper.predict: the plant at a predictor state in the present contact state (no
  // switching, no events).
  const ContactStep& predict(const VecRef& q, const VecRef& v, const VecRef& tau,
                             const VectorXd* disturbance, double baumgarte, double t,
                             bool project = false);
  // RealStep.acceleration_change: the change of qdd (n) when the torques change by dtau (m)
  // [N m or N], exact with friction (the friction force follows the change of lambda_h). At
  // the state of the last step() or predict(), with the model's last factorization: call it
  // before any other kkt on the model. out (n).
  void acceleration_change(const VecRef& dtau, VecOut out);

  const std::vector<ContactEvent>& events() const { return events_; }
  bool in_contact() const { return in_contact_; }
  void set_in_contact(bool c) { in_contact_ = c; }  // tests: start separated
  bool switched() const { return switched_; }
  // the velocities just before and after the latest impact (has_impact() false before one)
  bool has_impact() const { return has_impact_; }
  const VectorXd& impact_v_minus() const { return v_minus_; }
  const VectorXd& impact_v_plus() const { return v_plus_; }
  const ContactParams& params() const { return params_; }
  ConstrainedModel& model() { return model_; }
  // in contact, no events, no impact (a new run)
  void reset();

 private:
  void step_impl(const VecRef& tau, const VectorXd* d, double a, double t, bool project);
  // the step in contact (with friction) / without the contact rows, at (qin_, v) into out
  void contact_step(const VectorXd& v, const VecRef& tau, const VectorXd* d, double a,
                    bool project, ContactStep& out);
  void free_step(const VectorXd& v, const VecRef& tau, const VectorXd* d, double a,
                 bool project, ContactStep& out);
  void copy_kkt(const KKTStep& s, bool in_contact, ContactStep& out);
  void friction(ContactStep& out);
  void close_gap(const VectorXd& v, const VecRef& tau);  // qin_ moved so that h = 0
  void separate(ContactStep& out, double t, const VecRef& tau, const VectorXd* d, double a);

  ConstrainedModel& model_;
  ContactParams params_;
  Index n_, l_, N_;
  bool in_contact_ = true;
  bool switched_ = false;
  bool has_impact_ = false;
  std::vector<ContactEvent> events_;
  ContactStep step_, pred_;
  // the friction response of the last step()/predict() (RealStep._xf, _den)
  bool has_xf_ = false;
  VectorXd xf_;  // (N) sign * x_f
  double den_ = 1.0;
  // workspace
  VectorXd qin_, vin_, vw_, v_minus_, v_plus_, dv_, rhs1_, y1_;
  MatrixXd Jc_, rhs2_, X2_;
  Eigen::Matrix3d R_;
};

}  // namespace mobman
