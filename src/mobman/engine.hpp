// mobman::ClosedLoop: the whole closed-loop simulation in C++, the mirror of
// mobman_pin/sim/loop.py simulate() step by step (Plant.step with the projection first, the
// controller update every control_every steps, the fault checks, Plant.electrical_advance,
// the log row, the Heun / Euler / AB2 mechanics).
//
// The reference (at the control instants) and the disturbance (at t_k and t_k + dt_sim) come in
// as tables; the logs are preallocated arrays the caller owns. advance() allocates nothing
// (tests/test_engines.py counts malloc calls) and may be called in chunks: the state persists.
#pragma once

#include <string>
#include <vector>

#include "mobman/constrained_model.hpp"
#include "mobman/control.hpp"

namespace mobman {

enum class Integrator { Heun = 0, Euler = 1, AB2 = 2 };

// MotorParameters of the true motors (m each)
struct MotorSet {
  VectorXd L_a, R_a, K_e, K_N, G_r;  // [H], [Ohm], [V s/rad], [N m/A], [-]
  VectorXd v_max;                    // [V], empty: no limit
};

struct LoopSettings {
  double dt_sim = 5e-4;          // [s]
  int control_every = 1;         // controller period / dt_sim
  long n_steps = 0;              // the run is steps 0..n_steps
  int log_every = 1;
  double residual_bound = 1e-3;  // [m], [m/s]
  double baumgarte = 20.0;       // [1/s]
  int substeps = 2;              // electrical substeps per step
  Integrator integrator = Integrator::Heun;
};

// Row-major tables the caller owns (alive for the whole run).
struct Tables {
  // the reference at the control instants j * control_every * dt_sim, j = 0..n_ref-1
  const double* zeta = nullptr;       // (n_ref, p - k)
  const double* zeta_dot = nullptr;   // (n_ref, p - k)
  const double* zeta_ddot = nullptr;  // (n_ref, p - k)
  const double* lambda_d = nullptr;   // (n_ref, k)
  long n_ref = 0;
  // the disturbance d(t) (left-hand side): columns added into the generalized coordinates
  // dist_index; rows k = 0..n_steps at t_k = k dt_sim (dist) and at t_k + dt_sim (dist_next)
  std::vector<int> dist_index;
  const double* dist = nullptr;       // (n_steps + 1, dist_index.size())
  const double* dist_next = nullptr;  // (n_steps + 1, dist_index.size())
};

// The log arrays (row-major, n_log rows), as simulate() allocates them.
struct LogBuffers {
  long n_log = 0;
  double *t = nullptr, *q = nullptr, *v = nullptr, *I = nullptr, *voltage = nullptr,
         *I_ref = nullptr, *tau = nullptr, *lambda_h = nullptr, *lambda_d = nullptr,
         *zeta = nullptr, *zeta_d = nullptr, *zeta_dot_d = nullptr, *h = nullptr, *Av = nullptr,
         *Jv = nullptr, *contact_point = nullptr;
  bool* saturated = nullptr;
  // diagnostics (nullptr: not logged)
  double *e_zeta = nullptr, *e_lambda = nullptr, *u_a = nullptr, *u_b = nullptr, *r = nullptr,
         *I_d = nullptr, *delta = nullptr;
};

// The failing sample of a diverged run (SimulationDivergedError's fields).
struct Fault {
  bool set = false;
  double time = 0.0;
  std::string signal;
  double value = 0.0;
  double bound = 0.0;
  bool has_bound = false;
};

class ClosedLoop {
 public:
  // plant: the true model; nominal: the controller's; shared: nominal has the same Pinocchio
  // model and constraints as the plant, so the controller reads the plant's Pinocchio results
  // at the measured state instead of recomputing them. The models must outlive this object.
  ClosedLoop(ConstrainedModel& plant, ConstrainedModel& nominal, bool shared, MotorSet motors,
             std::vector<int> motor_v_index, HybridController controller, LoopSettings settings,
             std::string controller_label);

  void set_tables(const Tables& tables);
  void set_logs(const LogBuffers& logs);
  // the initial state q0, v0 (n), I0 (m); resets the controller and the counters
  void start(const VecRef& q0, const VecRef& v0, const VecRef& I0);

  // Steps k .. k_end - 1 (or up to the end of the run, or a fault); returns the next k. Throws
  // ControllerError (check_command), ActuationError, SingularPartitionError, SingularKKTError.
  long advance(long k_end);

  bool done() const { return done_; }
  const Fault& fault() const { return fault_; }
  long step() const { return k_; }         // the next step (after the run: its last k)
  long log_rows() const { return li_; }
  long saturated_steps() const { return sat_count_; }
  const char* loop_name() const { return loop_name_; }
  double time() const { return static_cast<double>(k_) * set_.dt_sim; }
  const VectorXd& q() const { return q_; }
  const VectorXd& v() const { return v_; }
  const VectorXd& I() const { return I_; }
  const HybridController& controller() const { return ctrl_; }

  // Seconds per call of only the Pinocchio calls one step makes (plant, controller when not
  // shared, second Heun stage), at the present state: the floor of a step's cost.
  double pinocchio_floor(long count);

 private:
  void electrical_advance();  // Plant.electrical_advance over dt_sim into I_new_, I_mean_, ...
  void log_row(double t, bool have_el);
  void fault_residual(double t, const char* name, double worst);
  const VectorXd* disturbance(const double* table, long k);  // row k of dist / dist_next

  ConstrainedModel& plant_;
  ConstrainedModel& nominal_;
  bool shared_;
  MotorSet mot_;
  std::vector<int> motor_v_index_;
  std::vector<int> plant_zeta_;  // the plant's zeta_indices (for the log's zeta)
  HybridController ctrl_;
  LoopSettings set_;
  std::string label_;
  Tables tab_;
  LogBuffers log_;
  Index n_, m_, k_h_, l_, nz_, nd_;
  int needs_ = 0;

  // state
  VectorXd q_, v_, I_;
  long k_ = 0, li_ = 0, sat_count_ = 0;
  bool done_ = false, started_ = false, have_cmd_ = false, have_prev_ = false;
  const char* loop_name_ = "";
  long ref_row_ = 0;
  Fault fault_;

  // workspace
  VectorXd GrKN_, tau_, dist_, omega_, emf_, Iw_, Inew_, I_new_, I_mean_, acc_, vsum_, volt_,
      vmean_, dI_, a1_, a2_, qp_, vp_, v_prev_, a1_prev_, qd_;
  bool sat_ = false;
};

}  // namespace mobman
