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

#include <memory>

#include "mobman/constrained_model.hpp"
#include "mobman/contact.hpp"
#include "mobman/control.hpp"
#include "mobman/sensors.hpp"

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
  // the contact model's and the sensors' signals (nullptr: not logged)
  bool* in_contact = nullptr;
  double *friction_force = nullptr, *friction_power = nullptr;
  double *q_meas = nullptr, *v_meas = nullptr, *I_meas = nullptr, *lambda_meas = nullptr;
  // diagnostics (nullptr: not logged)
  double *e_zeta = nullptr, *e_lambda = nullptr, *u_a = nullptr, *u_b = nullptr, *r = nullptr,
         *I_d = nullptr, *delta = nullptr;
};

// What advance() waits for when it returns before k_end (external controller mode).
enum class Wait { None = 0, Command = 1, Electrics = 2 };

// The running figures over every step (not only the logged ones): peaks of the applied
// voltages (per electrical substep), currents and torques per motor, with their times, and the
// largest constraint residuals.
struct RunningFigures {
  VectorXd v_peak, v_peak_t;   // (m) max |applied voltage| over every substep [V], its step [s]
  VectorXd I_peak, I_peak_t;   // (m) max |I| at every substep's end [A], its step [s]
  VectorXd vs_peak, vs_peak_t;  // (m) max |step-mean voltage| (the logged signal) [V], [s]
  VectorXd Is_peak, Is_peak_t;  // (m) max |I| at the steps (the logged signal) [A], [s]
  double h_max = 0.0, Av_max = 0.0, Jv_max = 0.0;  // [m], [m/s], [m/s]
  double h_max_t = 0.0, Av_max_t = 0.0, Jv_max_t = 0.0;
  void reset(Index m) {
    v_peak.setZero(m); v_peak_t.setZero(m); I_peak.setZero(m); I_peak_t.setZero(m);
    vs_peak.setZero(m); vs_peak_t.setZero(m); Is_peak.setZero(m); Is_peak_t.setZero(m);
    h_max = Av_max = Jv_max = 0.0;
    h_max_t = Av_max_t = Jv_max_t = 0.0;
  }
};

// The per-motor energy ledger over every electrical substep (mobman_pin/sim/signals.py
// EnergyLedger): the exact integrals over each substep for its held voltage and back-EMF [J]
// (m each).
// The mechanics' work over every step [J]: the motors' sum G_r K_N I_mean dq, the
// disturbance's -1/2 (d(t) + d(t + h)) . dq, the friction's h f . v_c (at the step's start).
struct EnergyLedger {
  VectorXd input, resistive, magnetic, back_emf;  // int v I, int R I^2, 1/2 L dI^2, int K_e w I
  double motor_work = 0.0, disturbance_work = 0.0, friction_work = 0.0;
  void reset(Index m) {
    input.setZero(m); resistive.setZero(m); magnetic.setZero(m); back_emf.setZero(m);
    motor_work = disturbance_work = friction_work = 0.0;
  }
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

  // External controller mode (a Python controller): advance() returns at every control
  // instant after the plant's step with waiting() == Wait::Command; the caller reads the
  // state, runs its controller and gives the command with set_command() (a shipped current
  // loop, run here) or set_external_loop() (its own loop: advance() then also returns before
  // every step's electrics with Wait::Electrics, and the caller gives them with
  // set_electrics() or fail_electrics()). The compiled controller is then not used.
  void set_external(bool on);
  bool external() const { return external_; }
  Wait waiting() const { return wait_; }
  // a shipped loop for the coming control period: kind, v_ff, I_ref (m), K (m) (K_d or K_p),
  // K_i, z (m) (PI), mu (r <= 3), delta; name: the loop's Python class name (for the info)
  // Returns whether the loop's voltages at the present currents are finite (check_command).
  bool set_command(LoopKind kind, const VecRef& v_ff, const VecRef& I_ref, const VecRef& K,
                   const VecRef& K_i, const VecRef& z, const VecRef& mu, double delta,
                   const std::string& name);
  // the caller's own loop: I_ref (m) for the log (NaN: none)
  void set_external_loop(const VecRef& I_ref, const std::string& name);
  // the step's electrics computed by the caller (Plant.electrical_advance): currents at the
  // end, mean current, mean applied voltage (m), saturated, the peaks over the substeps, and
  // the step's energies (4 m: ElectricalStep.energy row-major, added into the ledger)
  void set_electrics(const VecRef& I_new, const VecRef& I_mean, const VecRef& v_mean, bool sat,
                     const VecRef& v_abs_peak, const VecRef& I_abs_peak, const VecRef& energy);
  void fail_electrics(const std::string& message);  // a CurrentLoopError: "current loop (...)"
  // External mode, waiting for a command: the compiled controller's own update for this
  // instant instead (its loop drives the coming period; Simulation.step(None))
  void use_controller();
  // External mode, waiting for a command: replace the state q, v (n), I (m); step k is taken
  // again from its start (the plant's step, the measurement), so advance() returns at this
  // same instant waiting for a command. AB2 restarts with a Heun step.
  void set_state(const VecRef& q, const VecRef& v, const VecRef& I);
  const CurrentLoop& active_loop() const { return *loop_; }
  const RunningFigures& figures() const { return fig_; }
  const EnergyLedger& energy() const { return led_; }
  const KKTStep& last_step() const { return plant_.last_kkt(); }
  const VectorXd& step_lambda_h() const { return *sv_lambda_; }
  // the present step's constraint residuals h (k) [m], A v (l), J v (k) [m/s] (after a step)
  const VectorXd& step_h() const { return *sv_h_; }
  const VectorXd& step_Av() const { return *sv_Av_; }
  const VectorXd& step_Jv() const { return *sv_Jv_; }
  bool step_in_contact() const { return sv_in_contact_; }
  bool step_ready() const { return sv_h_ != nullptr; }  // a plant step was taken
  // the sum of the steps' mean applied voltages (m) [V] and their number since the last
  // command (set_command, set_external_loop, use_controller)
  const VectorXd& period_voltage_sum() const { return per_v_; }
  long period_steps() const { return per_n_; }

  // The contact model (plant/contact.py: unilateral contact, friction) on the plant's model;
  // call before start(). The stepper runs the plant model's kkt functions.
  void set_contact(const ContactParams& params);
  const ContactStepper* contact() const { return contact_.get(); }
  // The sensor models (plant/sensors.py) with their noise tables (alive for the run); call
  // before start(). The controller then sees the measured q, v, I, lambda_h.
  void set_sensors(const SensorSpec& spec, const SensorNoise& noise);
  const SensorSuite* sensors() const { return sensors_.get(); }
  // what the controller measures at the present control instant (the truth without sensors)
  const VectorXd& meas_q() const { return sensors_ ? sensors_->q_m : q_; }
  // (with encoders, a velocity or a pose sensor: the projected v_hat = H L zeta_dot at q_m)
  const VectorXd& meas_v() const { return sensors_ ? (projects() ? v_hat_ : sensors_->v_m) : v_; }
  // at this control instant: a sensor model measured a q or v other than the truth
  bool projects() const { return proj_now_; }
  const VectorXd& meas_I() const { return sensors_ ? sensors_->I_m : I_; }
  const VectorXd& meas_lambda() const { return sensors_ ? sensors_->lam_m : *sv_lambda_; }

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
  void track_peaks(double t_sub, const VectorXd& volt, const VectorXd& I);
  void log_row(double t, bool have_el);
  void fault_residual(double t, const char* name, double worst);
  void controller_update(double t, int needs);  // the compiled controller at this instant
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
  std::string ext_loop_name_;
  long ref_row_ = 0;
  Fault fault_;
  RunningFigures fig_;
  EnergyLedger led_;

  // external controller mode
  bool external_ = false, py_loop_ = false, bad_ = false, have_el_ = false;
  bool meas_fault_ = false;  // this step's measurement is not finite (a fault, no update)
  int stage_ = 0;  // where step k_ resumes: 0 start, 1 after the command, 2 after the electrics
  Wait wait_ = Wait::None;
  CurrentLoop ext_loop_;

  // the contact model and the sensors (null: the ideal plant)
  std::unique_ptr<ContactStepper> contact_;
  std::unique_ptr<SensorSuite> sensors_;
  VectorXd v_hat_;  // the laws' measured velocity with a sensor model (meas_v)
  bool proj_now_ = false;  // projects()
  bool state_ok_ = true;   // this step's q, v, I, qdd are finite (stage 0, read by stage 1)
  // electrical_advance's per-motor constants (L_a / R_a and the substep's exponentials), set
  // by start()
  VectorXd ex_tau_, ex_em1_, ex_em2_, ex_e_;
  // the present step's results (from the plant's KKTStep or the contact stepper's step)
  const VectorXd *sv_qdd_ = nullptr, *sv_lambda_ = nullptr, *sv_h_ = nullptr, *sv_Av_ = nullptr,
                 *sv_Jv_ = nullptr;
  bool sv_in_contact_ = true;
  Eigen::Vector3d sv_point_ = Eigen::Vector3d::Zero();
  const ContactStep* sv_cs_ = nullptr;
  const KKTStep* sv_stp_ = nullptr;  // the present control instant's plant step (or null)
  CurrentLoop* loop_ = nullptr;  // &ctrl_.loop or &ext_loop_
  VectorXd ext_I_ref_;
  VectorXd per_v_;  // period_voltage_sum()
  long per_n_ = 0;
  void new_period() { per_v_.setZero(); per_n_ = 0; }

  // workspace
  VectorXd GrKN_, tau_, dist_, omega_, emf_, Iw_, Inew_, I_new_, I_mean_, vsum_, volt_,
      vmean_, dI_, a1_, a2_, qp_, vp_, v_prev_, a1_prev_, qd_, intI_, ein_, er_, q_start_;
  bool sat_ = false;
};

}  // namespace mobman
