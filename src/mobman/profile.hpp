// mobman::StepProfile: where a closed-loop step's time goes, by part, behind a runtime flag
// (off by default: each timed scope then costs one load and a branch). Exclusive times: a scope
// inside another (the Pinocchio passes inside the controller's terms) charges its own part,
// not the outer one's; what no scope covers inside ClosedLoop::advance is "rest" (the
// integrator's arithmetic, the fault checks, the running figures, the energy ledger).
// Process-wide (one run at a time per process); benchmarks/profile_step.py reads it through
// _core.step_profile(). Each scope reads std::chrono::steady_clock twice (~20-40 ns a read):
// the profiled step is slower than the unprofiled one by about that times the scopes a step
// enters; the script prints both.
#pragma once

#include <chrono>

namespace mobman {

enum ProfPart : int {
  kProfRest = 0,    // ClosedLoop::advance outside every scope below
  kProfDynamics,    // the Pinocchio passes: crba + the constraint Jacobians (mass_pass), the
                    // bias forces and Adot v, Jdot v (velocity_pass), full evaluate()'s calls
  kProfKKT,         // the KKT factorization, its solves, the projection, acceleration_change
  kProfTerms,       // the controller's model terms (evaluate_control / evaluate) besides dynamics
  kProfLaw,         // HybridController::update and the loop's voltage
  kProfElectrics,   // electrical_advance (the implicit substeps, exact current, the ledger)
  kProfLog,         // log_row
  kProfContact,     // ContactStepper (besides its KKT and dynamics)
  kProfSensors,     // SensorSuite::measure
  kProfParts
};

inline const char* prof_part_name(int p) {
  static const char* names[kProfParts] = {"rest",    "dynamics", "kkt",     "terms",  "law",
                                          "electrics", "log",    "contact", "sensors"};
  return names[p];
}

struct StepProfile {
  using Clock = std::chrono::steady_clock;
  bool on = false;
  int cur = kProfRest;
  Clock::time_point last;
  double sec[kProfParts] = {};
  long steps = 0;
  void clear() {
    for (double& s : sec) s = 0.0;
    steps = 0;
    cur = kProfRest;
  }
  // charge the time since the last mark to the current part, and make `part` current
  int enter(int part) {
    const Clock::time_point t = Clock::now();
    sec[cur] += std::chrono::duration<double>(t - last).count();
    last = t;
    const int prev = cur;
    cur = part;
    return prev;
  }
};

inline StepProfile& step_profile() {
  static StepProfile p;
  return p;
}

// RAII: the scope's time to `part` (exclusive of nested scopes) when profiling is on
class ProfScope {
 public:
  explicit ProfScope(int part) : on_(step_profile().on) {
    if (on_) prev_ = step_profile().enter(part);
  }
  ~ProfScope() {
    if (on_) step_profile().enter(prev_);
  }
  ProfScope(const ProfScope&) = delete;
  ProfScope& operator=(const ProfScope&) = delete;

 private:
  bool on_;
  int prev_ = kProfRest;
};

}  // namespace mobman
