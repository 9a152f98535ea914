// mobman::ConstrainedModel: the C++ mirror of mobman_pin.model.projections.ConstrainedModel (partition
// null space only) for the shipped configuration: two wheels rolling without slipping
// (mobman_pin/model/constraints/wheels.py) and k points of end-effector frames on planes
// (mobman_pin/model/constraints/holonomic.py, PlaneContact).
//
// Units follow q: [m] and [rad]; forces [N], torques [N m]. Shapes: n = nv, l = 3, k contacts,
// p = n - l, m actuators.
//
// Every per-step function (evaluate, kkt, project, acceleration_change) works in workspace
// allocated by the constructor: no heap allocation (tests/test_compiled_model.py counts malloc
// calls). The results live in the object and are overwritten by the next call of the same
// function; copy what must outlive it.
#pragma once

#include <array>
#include <utility>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <Eigen/SVD>

#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>

#include "mobman/kkt_solver.hpp"

namespace mobman {

using Eigen::Index;
using MatrixXd = Eigen::MatrixXd;
using VectorXd = Eigen::VectorXd;
using Matrix6x = Eigen::Matrix<double, 6, Eigen::Dynamic>;
using VecRef = Eigen::Ref<const VectorXd>;
using VecOut = Eigen::Ref<VectorXd>;

// A partition block whose condition number exceeds max_condition (the Python
// SingularPartitionError: the bindings raise mobman_pin.exceptions.SingularPartitionError).
class SingularPartitionError : public std::runtime_error {
 public:
  SingularPartitionError(std::string what, std::vector<std::string> coordinates, double condition,
                         std::string hint);
  std::string what_block;                // "wheel partition" or "contact partition"
  std::vector<std::string> coordinates;  // the dependent coordinates' names
  double condition;                      // the block's condition number (inf when singular)
  std::string hint;                      // how to fix it
};

// The KKT matrix is exactly singular (LAPACK's info != 0 in Python): dependent constraints or
// a singular M. The bindings raise numpy.linalg.LinAlgError.
class SingularKKTError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A point of an end-effector frame on a plane: h(q) = normal . p(q) - offset.
struct PlaneContactSpec {
  pinocchio::FrameIndex frame_id = 0;
  Eigen::Vector3d point = Eigen::Vector3d::Zero();   // in the frame's axes [m]
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();  // unit normal (normalized here)
  double offset = 0.0;                                // [m]
};

// What the constructor needs, read from a Python ConstrainedModel (mobman_pin/sim/_engine.py).
struct ModelSpec {
  std::array<pinocchio::JointIndex, 2> wheel_joint_ids{};  // WheelRolling.joint_ids
  double wheel_radius = 0.0;                                // WheelRolling.radius [m]
  std::array<int, 3> wheel_rows{};  // WheelRolling.rows: kept rows of the 4 contact-point rows
  int theta_index = 2;              // index of base_theta in q
  std::vector<PlaneContactSpec> contacts;
  std::vector<int> independent;      // ConstrainedModel.ind: p indices into q
  std::vector<int> wheel_dependent;  // ConstrainedModel.dep: l indices into q
  std::vector<int> dependent;        // ConstrainedModel.di: k indices into eta
  std::vector<int> motion;           // ConstrainedModel.zi: p - k indices into eta
  MatrixXd B;                        // (n, m) input matrix
  double max_condition = 1e6;
  std::vector<std::string> wheel_dependent_names;  // for error messages
  std::vector<std::string> dependent_names;
};

// ModelTerms of projections.py, at one (q, v).
struct Terms {
  VectorXd q, v;            // (n)
  MatrixXd M, C;            // (n, n), M symmetric
  VectorXd G;               // (n)
  MatrixXd A, Adot;         // (l, n)
  VectorXd h;               // (k)
  MatrixXd J, Jdot;         // (k, n)
  MatrixXd H, Hdot;         // (n, p)
  MatrixXd J1, J1dot;       // (k, p)
  MatrixXd L, Ldot;         // (p, p - k)
  MatrixXd M1, C1;          // (p, p)
  VectorXd G1;              // (p)
  MatrixXd B1;              // (p, m)
  MatrixXd Cbar;            // (p, p - k): M1 Ldot + C1 L
  MatrixXd Z;               // (k, p)
  VectorXd eta_dot;         // (p)
  VectorXd zeta_dot;        // (p - k)
  MatrixXd M_L, C_L;        // (p - k, p - k)
  VectorXd G_L;             // (p - k)
  // evaluate_control() only (the controller's products, see there):
  VectorXd nle;             // (n) C v + G
  VectorXd Adv, Jdv;        // (l), (k) Adot v, Jdot v
  VectorXd hd;              // (n) Hdot eta_dot
  VectorXd ld;              // (p) Ldot zeta_dot
  VectorXd drift;           // (n) H Ldot zeta_dot + Hdot eta_dot [m/s^2, rad/s^2]
  // both: CG1 (p) = Cbar zeta_dot + G1; evaluate() forms it from Cbar (ModelTerms' terms, any
  // state), evaluate_control() as H^T (M drift + nle) (equal on the constraint manifolds)
  VectorXd CG1;
};

// What evaluate_control() computes besides H, Hdot, M1, B1, J1, J1dot, L, Ldot, Z, eta_dot,
// zeta_dot (bit flags).
enum ControlNeeds : int {
  kNeedCG1 = 1,      // CG1 = Cbar zeta_dot + G1 (nominal force law, computed torque)
  kNeedML = 2,       // M_L = L^T M1 L (computed torque)
  kNeedGravity = 4,  // G, G1, G_L (PD)
};

// The state and result of the last KKT solve (projections.py KKTStep, from kkt_step); the
// factorization it keeps serves project() and acceleration_change().
struct KKTStep {
  VectorXd q, v;       // (n) the state of the solve
  MatrixXd M;          // (n, n)
  VectorXd nle;        // (n) C v + G
  MatrixXd A;          // (l, n)
  VectorXd Adv;        // (l) Adot v
  VectorXd h;          // (k)
  MatrixXd J;          // (k, n)
  VectorXd Jdv;        // (k) Jdot v
  VectorXd qdd;        // (n) [m/s^2, rad/s^2]
  VectorXd lambda_n;   // (l) wheel multipliers [N]
  VectorXd lambda_h;   // (k) contact forces along the normals [N]
  VectorXd Av, Jv;     // (l), (k) velocity residuals A v, J v at v [m/s]
  bool valid = false;  // a factorization is held
  // the factorization holds the contact rows (kkt, kkt_projected); false after kkt_free /
  // kkt_free_projected (the wheels only; lambda_h is then 0, h and Jv still computed)
  bool contact = true;
};

class ConstrainedModel {
 public:
  // The model is copied. Throws std::invalid_argument on inconsistent sizes or indices.
  ConstrainedModel(const pinocchio::Model& model, const ModelSpec& spec);

  Index n() const { return n_; }
  Index l() const { return l_; }
  Index k() const { return k_; }
  Index p() const { return p_; }
  Index m() const { return m_; }
  const pinocchio::Model& model() const { return model_; }

  // Replace the bodies' inertias and the joints' armature (a controller's nominal model that
  // changed: mobman_pin.model.projections.ConstrainedModel.set_link_inertia). params (10,
  // njoints - 1): each joint's body as Pinocchio's dynamic parameters [m, m c, I_xx, I_xy,
  // I_yy, I_xz, I_yz, I_zz] (about the joint frame's origin; Inertia::toDynamicParameters),
  // column j - 1 for joint j; armature (nv) [kg m^2, kg]. The next evaluate()/kkt() use them.
  // Throws std::invalid_argument on wrong sizes, a non-finite value or a mass <= 0.
  void set_dynamic_parameters(const Eigen::Ref<const MatrixXd>& params, const VecRef& armature);
  pinocchio::Data& data() { return data_; }
  const ModelSpec& spec() const { return spec_; }

  // All terms at (q [m, rad], v [m/s, rad/s]) (ConstrainedModel.evaluate). Runs crba,
  // computeCoriolisMatrix, computeGeneralizedGravity, computeJointJacobiansTimeVariation,
  // updateFramePlacements. Throws SingularPartitionError.
  const Terms& evaluate(const VecRef& q, const VecRef& v);
  const Terms& terms() const { return terms_; }

  // Constrained forward dynamics from the KKT system with Baumgarte gain a [1/s]
  // (ConstrainedModel.forward_dynamics, Plant.accelerations):
  //   [[M, -Abar^T], [Abar, 0]] [qdd; lambda] = [B tau - nle - d; -Adot v - a A v;
  //                                               -Jdot v - 2 a J v - a^2 h],  Abar = [A; J].
  // tau (m) [N m or N]; disturbance (n) [N, N m] on the left-hand side, or nullptr. Runs crba
  // (M and, in Pinocchio's WORLD convention, the joint placements and Jacobians: A, J, h) and
  // nonLinearEffects (nle, and the bodies' velocities and bias accelerations: Adot v and Jdot v
  // as the classical accelerations of the wheel joints and the contact points at qdd = 0,
  // instead of the Jacobians' time variations). Solved through the Schur complement
  // (KKTSolver). Throws SingularKKTError.
  const KKTStep& kkt(const VecRef& q, const VecRef& v, const VecRef& tau, const VectorXd* disturbance,
                     double baumgarte);
  const KKTStep& last_kkt() const { return kkt_; }

  // ConstrainedModel.kkt_step(project=True) (the plant's step): M, A, J, h at q and the KKT
  // factorization; v projected with it (project()); then nle, Adot v, Jdot v at the projected v
  // and the solve. The result's v is the projected velocity. Runs crba and nonLinearEffects
  // (see kkt()).
  const KKTStep& kkt_projected(const VecRef& q, const VecRef& v, const VecRef& tau,
                               const VectorXd* disturbance, double baumgarte);

  // The terms a controller reads at (q, v) (HybridController.update), computed with the
  // products the laws use instead of the full Coriolis matrix: H, M1, B1, J1, L, Z, eta_dot,
  // zeta_dot, M, nle, A, Adv, h, J, Jdv always; the ControlNeeds flags add CG1 = Cbar zeta_dot +
  // G1 = H^T (M drift + nle) with drift = H Ldot zeta_dot + Hdot eta_dot (hd, ld: from Adot v
  // and Jdot v alone), M_L, and G, G1, G_L. These equal ModelTerms' on both constraint
  // manifolds, where L zeta_dot = eta_dot and H eta_dot = v (the measured v is projected). C,
  // C1, Cbar, C_L, Hdot, J1dot, Ldot are not computed. With `shared` (the last kkt of a model
  // with the same Pinocchio model and constraints, at this very (q, v)), M, nle, A, Adv, h, J,
  // Jdv are read from it instead of calling Pinocchio (not copied: the terms' M, nle, A, Adv,
  // h, J, Jdv then keep an earlier call's values). Throws SingularPartitionError.
  //
  // With `project_v` (the measured state of a sensor model, docs/deviations.md) the velocity
  // is first replaced by the partition's v_hat = H(q) L(q) zeta_dot (zeta_dot = v's motion
  // components v[ind[motion]]): every term is then at (q, v_hat), which is on the velocity
  // constraints at q, and Terms::v holds v_hat. `shared` must be null then.
  const Terms& evaluate_control(const VecRef& q, const VecRef& v, int needs,
                                const KKTStep* shared, bool project_v = false);

  // The measured velocity the laws take (sensors.py's projected_velocity): out = H(q) L(q)
  // zeta_dot with zeta_dot = v[ind[motion]] (n). Runs the kinematics at q into the shared
  // Data and overwrites the terms' H, J1, L. out may alias v. Throws SingularPartitionError.
  void velocity_from_measured(const VecRef& q, const VecRef& v, VecOut out);

  // The M-weighted projection of v (n) onto {A v = 0, J v = 0} at the last kkt() state, with its
  // factorization (Plant.project_velocity): out = v + dv, [[M, -Abar^T], [Abar, 0]] [dv; mu] =
  // [0; -Abar v]. out may alias v. Throws std::logic_error before any kkt().
  void project(const VecRef& v, VecOut out);

  // Change of qdd (n) when the actuator torques change by dtau (m) [N m or N] at the last kkt()
  // state (the KKT system is linear in tau). For motor currents, dtau = G_r K_N dI
  // (Plant.acceleration_change). out (n).
  void acceleration_change(const VecRef& dtau, VecOut out);

  // World position [m] of contact i's point at the last evaluate()/kkt() state.
  Eigen::Vector3d contact_position(Index i) const;

  // -- what the contact model (contact.hpp, plant/contact.py) needs; allocation-free --------

  // ConstrainedModel.kkt_step(contact=False): the KKT system without the contact rows (the
  // wheels only, Baumgarte a [1/s] on the wheels only),
  //   [[M, -A^T], [A, 0]] [qdd; lambda_n] = [B tau - nle - d; -Adot v - a A v].
  // The step still reports h (k) and Jv = J v (k) at (q, v); lambda_h is set to 0. The result's
  // `contact` is false, and project(), acceleration_change() and kkt_solve() then use this
  // wheels-only factorization (project() onto {A v = 0}). Throws SingularKKTError.
  const KKTStep& kkt_free(const VecRef& q, const VecRef& v, const VecRef& tau,
                          const VectorXd* disturbance, double baumgarte);
  // kkt_free with v first projected onto {A v = 0} with the wheels-only factorization
  // (kkt_step(project=True, contact=False)); the result's v is the projected velocity.
  const KKTStep& kkt_free_projected(const VecRef& q, const VecRef& v, const VecRef& tau,
                                    const VectorXd* disturbance, double baumgarte);
  // Rows of the last factorization: n + l + k (kkt, kkt_projected) or n + l (kkt_free*).
  Index kkt_size() const { return n_ + l_ + (kkt_.contact ? k_ : 0); }
  // Solve the last factorized KKT system [[M, -Abar^T], [Abar, 0]] [x; lambda] = rhs column by
  // column (KKTStep.solve): rhs and out (kkt_size(), c) with c >= 1; out may be rhs. Both must
  // be contiguous column-major (an Eigen::MatrixXd or VectorXd) to avoid a temporary copy.
  // Throws std::logic_error before any kkt().
  void kkt_solve(const Eigen::Ref<const MatrixXd>& rhs, Eigen::Ref<MatrixXd> out);
  // Contact i's point at the last kkt()/kkt_free()/evaluate() state: its world-frame linear
  // Jacobian Jc (3, n) = J_v - [R point]x J_w (LOCAL_WORLD_ALIGNED frame Jacobian; the point
  // term only when point != 0, as plant/contact.py) and the frame's world rotation R.
  void contact_jacobian(Index i, Eigen::Ref<MatrixXd> Jc, Eigen::Matrix3d& R);
  // The mass matrix M(q) (n, n), symmetric (crba at q, WORLD convention, into the shared
  // pinocchio::Data). Valid until the next call.
  const MatrixXd& mass_matrix(const VecRef& q);

  // Only the Pinocchio calls (and Jacobian getters) that evaluate() (what = 0), kkt() or
  // kkt_projected() (1, 2) or evaluate_control() without sharing (3; with the gravity for
  // kNeedGravity in `needs`) make, or the gravity alone (4), at (q, v): the floor of their
  // cost, for benchmarks.
  void pinocchio_calls(const VecRef& q, const VecRef& v, int what, int needs = 0);

 private:
  void check_sizes(const VecRef& q, const VecRef& v) const;
  void joint_jacobians();                          // Js_, dJs_ from data_
  void wheel_terms(const VectorXd& q, const VectorXd& v, MatrixXd& A, MatrixXd& Ad);
  void contact_terms(const VectorXd& v, VectorXd& h, MatrixXd& J, MatrixXd& Jd);
  void null_space(const MatrixXd& A, const MatrixXd& Ad);  // terms_.H, terms_.Hdot
  void wheel_matrix(const VectorXd& q, MatrixXd& A);     // A only (joint Jacobians computed)
  void contact_rows(MatrixXd& J, VectorXd& h);           // J and h from oMi (after crba)
  // crba at q: M (symmetric), A, J, h
  void mass_pass(const VectorXd& q, MatrixXd& M, MatrixXd& A, MatrixXd& J, VectorXd& h);
  // nonLinearEffects at (q, v) after mass_pass at q: nle, Adot v, Jdot v
  void velocity_pass(const VectorXd& q, const VectorXd& v, VectorXd& nle, VectorXd& Adv,
                     VectorXd& Jdv);
  // terms_.J1, L (and with `dots` J1dot, Ldot), Z from J, H (Jdot, Hdot), M1
  void contact_partition(bool dots = true, const MatrixXd* J = nullptr);  // J: terms_.J if null
  void null_space_H(const MatrixXd& A);  // terms_.H only (with the wheel-partition screen)
  void reduced_Z();  // terms_.Z from M1 and J1 (Cholesky factors)
  void factorize(const MatrixXd& M, const MatrixXd& A, const MatrixXd& J);  // solver_
  void solve_dynamics(const VecRef& tau, const VectorXd* disturbance, double a);  // kkt_ results
  void apply_B(const VecRef& tau, double* out) const;   // out = B tau (n)
  void solve_free(const VecRef& tau, const VectorXd* disturbance, double a);  // kkt_free's solve

  pinocchio::Model model_;
  pinocchio::Data data_;
  ModelSpec spec_;
  Index n_, l_, k_, p_, m_;

  Terms terms_;
  KKTStep kkt_;

  // wheel constraint: K (6, 12) = [(Rc P)[rows]; (Rs P)[rows]]; stacked joint Jacobians (12, n)
  Eigen::Matrix<double, 6, 12> K_;
  std::array<std::vector<std::pair<int, double>>, 6> K_nz_;  // K's nonzeros by row
  MatrixXd Js_, dJs_, T_, dT_;
  Matrix6x J6_, dJ6_;
  // contacts
  Eigen::Matrix<double, 1, Eigen::Dynamic> row_;

  // wheel partition
  MatrixXd AD_, AI_, XD_, AdH_;
  Eigen::PartialPivLU<MatrixXd> luA_;
  Eigen::JacobiSVD<MatrixXd> svdAD_, svdA_;
  // the fast wheel partition (evaluate_control): A_D is 3 x 3
  Eigen::Matrix3d AD3_;
  Eigen::Matrix<double, 3, Eigen::Dynamic> AI3_, XD3_;
  Eigen::PartialPivLU<Eigen::Matrix3d> luA3_;
  // Z through Cholesky factors (evaluate_control)
  MatrixXd Lc_, W_, Yz_, Sz_;
  VectorXd zk_;
  // contact partition
  MatrixXd J2_, Jz_, XL_, J1dL_, MH_, MHdCH_;
  Eigen::PartialPivLU<MatrixXd> luJ2_;
  Eigen::JacobiSVD<MatrixXd> svdJ2_, svdJ1_;
  Eigen::LLT<MatrixXd> llt1_, llt2_;
  MatrixXd M1iJ1T_, S_;
  MatrixXd LtM1_;
  // KKT
  KKTSolver solver_;
  KKTSolver solver_free_;  // the wheels only (kkt_free)
  MatrixXd J0_;            // (0, n): no contact rows
  MatrixXd Mq_;            // mass_matrix()
  Matrix6x Jc6_;           // contact_jacobian()
  VectorXd rhs_, sol_;
  VectorXd vtmp_, qb_, vb_, ptmp_, ntmp_, ftmp_, gtmp_, ktmp_;
  void partition_velocity();  // terms_.v <- H L zeta_dot (evaluate_control, velocity_from_measured)
  std::vector<int> B_row_;  // B's nonzero row of each column when B selects (else empty)
  Eigen::Matrix<double, 12, 1> jv_, djv_;
  Eigen::Matrix<double, 6, 1> tv_, dtv_;
  // nle in the world frame from crba's (WORLD) kinematics (world_bias): every joint has one
  // velocity and a constant motion subspace in its frame (revolute, prismatic); else
  // pinocchio::nonLinearEffects
  bool world_bias_ = false;
  pinocchio::container::aligned_vector<pinocchio::Motion> ov_, oa_;
  pinocchio::container::aligned_vector<pinocchio::Force> of_;
  std::vector<int> joint_v_;  // each joint's velocity index (world_bias)
  void world_bias(const VectorXd& v, VectorXd& nle);  // nle, ov_, oa_ (after mass_pass at q)
  // a point p [m] (world) of joint j's body: its velocity and classical acceleration at
  // qdd = 0 (gravity left out), world-aligned, from ov_, oa_
  void world_point(pinocchio::JointIndex j, const Eigen::Vector3d& p, Eigen::Vector3d& vel,
                   Eigen::Vector3d& acc) const;
};

}  // namespace mobman
