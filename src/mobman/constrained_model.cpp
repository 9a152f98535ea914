// Implementation of mobman::ConstrainedModel; the equations and their order follow
// mobman_pin/model/projections.py, constraints/wheels.py, constraints/holonomic.py and
// the KKT step's project and acceleration_change (projections.py KKTStep, which
// mobman_pin/plant/plant.py's PlantStep calls).
#include "mobman/constrained_model.hpp"
#include "mobman/profile.hpp"

#include <cmath>
#include <limits>
#include <sstream>

#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/rnea.hpp>

namespace mobman {

namespace {

std::string join(const std::vector<std::string>& names) {
  std::ostringstream s;
  s << "[";
  for (size_t i = 0; i < names.size(); ++i) s << (i ? ", " : "") << "'" << names[i] << "'";
  s << "]";
  return s.str();
}

void check_index(int i, Index size, const char* what) {
  if (i < 0 || i >= size) {
    std::ostringstream s;
    s << what << ": index " << i << " is outside [0, " << size << ")";
    throw std::invalid_argument(s.str());
  }
}

// M from crba holds the upper triangle only: copy it into the lower one.
template <typename Mat>
void symmetrize_upper(Mat& M) {
  const Index n = M.rows();
  for (Index j = 0; j < n; ++j)
    for (Index i = j + 1; i < n; ++i) M(i, j) = M(j, i);
}

const char* kWheelHint =
    "Choose other independent coordinates (for a base heading near +-90 deg, make base_x "
    "independent and base_y dependent, or the reverse).";
const char* kContactHint =
    "The dependent joint barely moves the contact along the normal here; name another arm joint "
    "as dependent, or move the arm away from this pose.";

}  // namespace

SingularPartitionError::SingularPartitionError(std::string what, std::vector<std::string> coords,
                                               double cond, std::string hint_)
    : std::runtime_error(what + ": the coordinates " + join(coords) +
                         " give a singular partition at this state (condition number " +
                         std::to_string(cond) + "). " + hint_),
      what_block(std::move(what)),
      coordinates(std::move(coords)),
      condition(cond),
      hint(std::move(hint_)) {}

ConstrainedModel::ConstrainedModel(const pinocchio::Model& model, const ModelSpec& spec)
    : model_(model), data_(model), spec_(spec) {
  n_ = model_.nv;
  if (model_.nq != model_.nv)
    throw std::invalid_argument("the model must have nq == nv (mobman_pin writes every joint "
                                "with one coordinate)");
  {
    static const char* const kConstantS[] = {
        "JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned",
        "JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"};
    world_bias_ = true;
    for (std::size_t i = 1; i < model_.joints.size(); ++i) {
      const std::string name = model_.joints[i].shortname();
      bool ok = model_.joints[i].nv() == 1;
      if (ok) {
        ok = false;
        for (const char* c : kConstantS) ok |= name == c;
      }
      world_bias_ &= ok;
    }
    joint_v_.assign(model_.njoints, 0);
    for (std::size_t i = 1; i < model_.joints.size(); ++i) joint_v_[i] = model_.joints[i].idx_v();
    ov_.assign(model_.njoints, pinocchio::Motion::Zero());
    oa_.assign(model_.njoints, pinocchio::Motion::Zero());
    of_.assign(model_.njoints, pinocchio::Force::Zero());
  }
  l_ = 3;
  k_ = static_cast<Index>(spec_.contacts.size());
  p_ = n_ - l_;
  m_ = spec_.B.cols();
  if (spec_.B.rows() != n_) throw std::invalid_argument("B must have nv rows");
  if (static_cast<Index>(spec_.independent.size()) != p_)
    throw std::invalid_argument("independent: expected p = nv - 3 indices");
  if (static_cast<Index>(spec_.wheel_dependent.size()) != l_)
    throw std::invalid_argument("wheel_dependent: expected 3 indices");
  if (static_cast<Index>(spec_.dependent.size()) != k_)
    throw std::invalid_argument("dependent: expected one index (into eta) per contact");
  if (static_cast<Index>(spec_.motion.size()) != p_ - k_)
    throw std::invalid_argument("motion: expected p - k indices (into eta)");
  if (!(spec_.wheel_radius > 0)) throw std::invalid_argument("wheel radius must be > 0 m");
  std::vector<int> seen(n_, 0);
  for (int i : spec_.independent) { check_index(i, n_, "independent"); seen[i]++; }
  for (int i : spec_.wheel_dependent) { check_index(i, n_, "wheel_dependent"); seen[i]++; }
  for (Index i = 0; i < n_; ++i)
    if (seen[i] != 1)
      throw std::invalid_argument("independent and wheel_dependent must partition 0..nv-1");
  std::vector<int> seen_eta(p_, 0);
  for (int i : spec_.dependent) { check_index(i, p_, "dependent"); seen_eta[i]++; }
  for (int i : spec_.motion) { check_index(i, p_, "motion"); seen_eta[i]++; }
  for (Index i = 0; i < p_; ++i)
    if (seen_eta[i] != 1) throw std::invalid_argument("dependent and motion must partition 0..p-1");
  for (int r : spec_.wheel_rows) check_index(r, 4, "wheel_rows");
  check_index(spec_.theta_index, n_, "theta_index");
  for (auto jid : spec_.wheel_joint_ids)
    check_index(static_cast<int>(jid), model_.njoints, "wheel joint id");
  for (auto& c : spec_.contacts) {
    check_index(static_cast<int>(c.frame_id), model_.nframes, "contact frame id");
    const double nn = c.normal.norm();
    if (!(nn > 1e-12)) throw std::invalid_argument("plane normal must be a non-zero 3-vector");
    c.normal /= nn;
  }
  if (spec_.wheel_dependent_names.size() != static_cast<size_t>(l_))
    spec_.wheel_dependent_names.assign(l_, "?");
  if (spec_.dependent_names.size() != static_cast<size_t>(k_)) spec_.dependent_names.assign(k_, "?");

  // K = [(Rc P)[rows]; (Rs P)[rows]] (wheels.py): P maps the stacked 6-row LOCAL_WORLD_ALIGNED
  // joint Jacobians of the two wheels to their contact points' xy velocities
  const double r = spec_.wheel_radius;
  Eigen::Matrix<double, 4, 12> P = Eigen::Matrix<double, 4, 12>::Zero();
  for (int w = 0; w < 2; ++w) {
    P(2 * w, 6 * w + 0) = 1.0;
    P(2 * w, 6 * w + 4) = -r;
    P(2 * w + 1, 6 * w + 1) = 1.0;
    P(2 * w + 1, 6 * w + 3) = r;
  }
  Eigen::Matrix4d Rs = Eigen::Matrix4d::Zero();
  for (int w = 0; w < 2; ++w) {
    Rs(2 * w, 2 * w + 1) = 1.0;
    Rs(2 * w + 1, 2 * w) = -1.0;
  }
  const Eigen::Matrix<double, 4, 12> RsP = Rs * P;
  for (int i = 0; i < 3; ++i) {
    K_.row(i) = P.row(spec_.wheel_rows[i]);
    K_.row(3 + i) = RsP.row(spec_.wheel_rows[i]);
  }
  for (int r = 0; r < 6; ++r)
    for (int j = 0; j < 12; ++j)
      if (K_(r, j) != 0.0) K_nz_[r].emplace_back(j, K_(r, j));

  const Index n = n_, l = l_, k = k_, p = p_, m = m_, z = p_ - k_;
  Js_.setZero(12, n);
  dJs_.setZero(12, n);
  T_.setZero(6, n);
  dT_.setZero(6, n);
  J6_.setZero(6, n);
  dJ6_.setZero(6, n);
  row_.setZero(1, n);

  Terms& t = terms_;
  t.q.setZero(n); t.v.setZero(n);
  t.M.setZero(n, n); t.C.setZero(n, n); t.G.setZero(n);
  t.A.setZero(l, n); t.Adot.setZero(l, n);
  t.h.setZero(k); t.J.setZero(k, n); t.Jdot.setZero(k, n);
  t.H.setZero(n, p); t.Hdot.setZero(n, p);
  t.J1.setZero(k, p); t.J1dot.setZero(k, p);
  t.L.setZero(p, z); t.Ldot.setZero(p, z);
  t.M1.setZero(p, p); t.C1.setZero(p, p); t.G1.setZero(p); t.B1.setZero(p, m);
  t.Cbar.setZero(p, z); t.Z.setZero(k, p);
  t.eta_dot.setZero(p); t.zeta_dot.setZero(z);
  t.M_L.setZero(z, z); t.C_L.setZero(z, z); t.G_L.setZero(z);
  t.nle.setZero(n); t.drift.setZero(n); t.CG1.setZero(p);
  t.Adv.setZero(l); t.Jdv.setZero(k); t.hd.setZero(n); t.ld.setZero(p);
  for (Index j = 0; j < p; ++j) t.H(spec_.independent[j], j) = 1.0;  // H's identity rows
  if (k == 0) t.L.setIdentity();
  else
    for (Index j = 0; j < z; ++j) t.L(spec_.motion[j], j) = 1.0;     // L's identity rows

  KKTStep& s = kkt_;
  s.q.setZero(n); s.v.setZero(n); s.M.setZero(n, n); s.nle.setZero(n);
  s.A.setZero(l, n); s.Adv.setZero(l); s.h.setZero(k); s.J.setZero(k, n);
  s.Jdv.setZero(k); s.qdd.setZero(n); s.lambda_n.setZero(l); s.lambda_h.setZero(k);
  s.Av.setZero(l); s.Jv.setZero(k);

  AD_.setZero(l, l); AI_.setZero(l, p); XD_.setZero(l, p); AdH_.setZero(l, p);
  luA_ = Eigen::PartialPivLU<MatrixXd>(l);
  svdAD_ = Eigen::JacobiSVD<MatrixXd>(l, l);
  svdA_ = Eigen::JacobiSVD<MatrixXd>(l, n);
  J2_.setZero(k, k); Jz_.setZero(k, z); XL_.setZero(k, z); J1dL_.setZero(k, z);
  MH_.setZero(n, p); MHdCH_.setZero(n, p);
  luJ2_ = Eigen::PartialPivLU<MatrixXd>(k);
  svdJ2_ = Eigen::JacobiSVD<MatrixXd>(k, k);
  svdJ1_ = Eigen::JacobiSVD<MatrixXd>(k, p);
  llt1_ = Eigen::LLT<MatrixXd>(p);
  llt2_ = Eigen::LLT<MatrixXd>(k);
  M1iJ1T_.setZero(p, k); S_.setZero(k, k);
  LtM1_.setZero(z, p);
  const Index N = n + l + k;
  solver_.resize(n, l + k);
  solver_free_.resize(n, l);
  J0_.setZero(0, n);
  Mq_.setZero(n, n);
  Jc6_.setZero(6, n);
  rhs_.setZero(N);
  sol_.setZero(N);
  ftmp_.setZero(n);
  gtmp_.setZero(l + k);
  ktmp_.setZero(k);
  // B selects one coordinate per motor (robot.B): B tau is a scatter
  B_row_.clear();
  bool selects = true;
  for (Index j = 0; j < m && selects; ++j) {
    int row = -1;
    for (Index i = 0; i < n; ++i) {
      const double b = spec_.B(i, j);
      if (b == 1.0 && row < 0) row = static_cast<int>(i);
      else if (b != 0.0) selects = false;
    }
    if (row < 0) selects = false;
    B_row_.push_back(row);
  }
  if (!selects) B_row_.clear();
  AD3_.setZero();
  AI3_.setZero(3, p);
  XD3_.setZero(3, p);
  Lc_.setZero(p, p);
  W_.setZero(p, k);
  Yz_.setZero(p, k);
  Sz_.setZero(k, k);
  zk_.setZero(k);
  vtmp_.setZero(n);
  qb_.setZero(n);
  vb_.setZero(n);
  ptmp_.setZero(p);
  ntmp_.setZero(n);
}

void ConstrainedModel::set_dynamic_parameters(const Eigen::Ref<const MatrixXd>& params,
                                              const VecRef& armature) {
  const Index nb = static_cast<Index>(model_.njoints) - 1;
  if (params.rows() != 10 || params.cols() != nb || armature.size() != model_.nv) {
    std::ostringstream s;
    s << "set_dynamic_parameters: params must be (10, " << nb << ") and armature (" << model_.nv
      << "), got (" << params.rows() << ", " << params.cols() << ") and (" << armature.size()
      << ")";
    throw std::invalid_argument(s.str());
  }
  if (!params.allFinite() || !armature.allFinite() || (armature.array() < 0.0).any())
    throw std::invalid_argument("set_dynamic_parameters: non-finite values or a negative armature");
  for (Index j = 0; j < nb; ++j)
    if (params(0, j) < 0.0 || (params(0, j) == 0.0 && params.col(j).segment<3>(1).cwiseAbs().maxCoeff() != 0.0))
      throw std::invalid_argument("set_dynamic_parameters: a body with a negative mass, or a "
                                  "first moment without mass");
  for (Index j = 0; j < nb; ++j) {
    const Eigen::Matrix<double, 10, 1> pj = params.col(j);
    pinocchio::Inertia& I = model_.inertias[static_cast<std::size_t>(j + 1)];
    if (pj[0] > 0.0) {
      I = pinocchio::Inertia::FromDynamicParameters(pj);
    } else {  // a massless body (a base joint's): its rotational inertia alone, if any
      const Eigen::Matrix<double, 6, 1> rot = pj.tail<6>();
      I = pinocchio::Inertia(0.0, Eigen::Vector3d::Zero(), pinocchio::Symmetric3(rot));
    }
  }
  model_.armature = armature;
}

void ConstrainedModel::check_sizes(const VecRef& q, const VecRef& v) const {
  if (q.size() != n_ || v.size() != n_) {
    std::ostringstream s;
    s << "q and v must have nv = " << n_ << " entries, got " << q.size() << " and " << v.size();
    throw std::invalid_argument(s.str());
  }
}

void ConstrainedModel::joint_jacobians() {
  for (int w = 0; w < 2; ++w) {
    J6_.setZero();  // the getters add into their output
    pinocchio::getJointJacobian(model_, data_, spec_.wheel_joint_ids[w],
                                pinocchio::LOCAL_WORLD_ALIGNED, J6_);
    Js_.middleRows<6>(6 * w) = J6_;
    dJ6_.setZero();
    pinocchio::getJointJacobianTimeVariation(model_, data_, spec_.wheel_joint_ids[w],
                                             pinocchio::LOCAL_WORLD_ALIGNED, dJ6_);
    dJs_.middleRows<6>(6 * w) = dJ6_;
  }
}

// WheelRolling.matrix_and_dot: A = c T_c + s T_s, Adot = c dT_c + s dT_s + theta' (c T_s - s T_c)
void ConstrainedModel::wheel_terms(const VectorXd& q, const VectorXd& v, MatrixXd& A,
                                   MatrixXd& Ad) {
  joint_jacobians();
  T_.noalias() = K_ * Js_;
  dT_.noalias() = K_ * dJs_;
  const double th = q[spec_.theta_index];
  const double wd = v[spec_.theta_index];
  const double c = std::cos(th), s = std::sin(th);
  A = c * T_.topRows<3>() + s * T_.bottomRows<3>();
  Ad = c * dT_.topRows<3>() + s * dT_.bottomRows<3>() + (wd * c) * T_.bottomRows<3>() -
       (wd * s) * T_.topRows<3>();
}

// PlaneContact.terms for every contact: h = n . p - c, J = n^T (J_v - [rp]x J_w),
// Jdot = n^T (dJ_v - [rp]x dJ_w - [w x rp]x J_w)
void ConstrainedModel::contact_terms(const VectorXd& v, VectorXd& h, MatrixXd& J, MatrixXd& Jd) {
  for (Index i = 0; i < k_; ++i) {
    const PlaneContactSpec& c = spec_.contacts[i];
    J6_.setZero();
    pinocchio::getFrameJacobian(model_, data_, c.frame_id, pinocchio::LOCAL_WORLD_ALIGNED, J6_);
    dJ6_.setZero();
    pinocchio::getFrameJacobianTimeVariation(model_, data_, c.frame_id,
                                             pinocchio::LOCAL_WORLD_ALIGNED, dJ6_);
    const pinocchio::SE3& Mf = data_.oMf[c.frame_id];
    const Eigen::Vector3d& nrm = c.normal;
    const Eigen::Vector3d rp = Mf.rotation() * c.point;
    const Eigen::Vector3d w = J6_.bottomRows<3>() * v;
    // n^T [a]x = (n x a)^T
    const Eigen::Vector3d s1 = nrm.cross(rp);
    const Eigen::Vector3d s2 = nrm.cross(w.cross(rp));
    row_.noalias() = nrm.transpose() * J6_.topRows<3>();
    row_.noalias() -= s1.transpose() * J6_.bottomRows<3>();
    J.row(i) = row_;
    row_.noalias() = nrm.transpose() * dJ6_.topRows<3>();
    row_.noalias() -= s1.transpose() * dJ6_.bottomRows<3>();
    row_.noalias() -= s2.transpose() * J6_.bottomRows<3>();
    Jd.row(i) = row_;
    h[i] = nrm.dot(Mf.translation() + rp) - c.offset;
  }
}

// WheelRolling.matrix: A = c T_c + s T_s from the joint Jacobians alone
void ConstrainedModel::wheel_matrix(const VectorXd& q, MatrixXd& A) {
  for (int w = 0; w < 2; ++w) {
    J6_.setZero();
    pinocchio::getJointJacobian(model_, data_, spec_.wheel_joint_ids[w],
                                pinocchio::LOCAL_WORLD_ALIGNED, J6_);
    Js_.middleRows<6>(6 * w) = J6_;
  }
  // T = K Js with K's few nonzeros (K_nz_), then A = c T_c + s T_s
  const double th = q[spec_.theta_index];
  const double c = std::cos(th), s = std::sin(th);
  const Index n = n_;
  for (Index col = 0; col < n; ++col) {
    const double* js = Js_.data() + col * 12;
    double t[6];
    for (int r = 0; r < 6; ++r) {
      double x = 0.0;
      for (const auto& e : K_nz_[r]) x += e.second * js[e.first];
      t[r] = x;
    }
    for (int r = 0; r < 3; ++r) A(r, col) = c * t[r] + s * t[3 + r];
  }
}

// PlaneContact.terms' h and J for every contact, from the joint placements and Jacobians
// (after crba): h = n . (p_f + R_f point) - c, J = n^T (J_v - [rp]x J_w)
void ConstrainedModel::contact_rows(MatrixXd& J, VectorXd& h) {
  for (Index i = 0; i < k_; ++i) {
    const PlaneContactSpec& c = spec_.contacts[i];
    const pinocchio::Frame& fr = model_.frames[c.frame_id];
    J6_.setZero();
    pinocchio::getFrameJacobian(model_, data_, c.frame_id, pinocchio::LOCAL_WORLD_ALIGNED, J6_);
    const pinocchio::SE3 oMf = data_.oMi[fr.parentJoint] * fr.placement;
    const Eigen::Vector3d rp = oMf.rotation() * c.point;
    const Eigen::Vector3d s1 = c.normal.cross(rp);
    row_.noalias() = c.normal.transpose() * J6_.topRows<3>();
    row_.noalias() -= s1.transpose() * J6_.bottomRows<3>();
    J.row(i) = row_;
    h[i] = c.normal.dot(oMf.translation() + rp) - c.offset;
  }
}

void ConstrainedModel::mass_pass(const VectorXd& q, MatrixXd& M, MatrixXd& A, MatrixXd& J,
                                 VectorXd& h) {
  ProfScope prof_(kProfDynamics);
  // the WORLD convention also leaves the joint placements data.oMi and Jacobians data.J
  pinocchio::crba(model_, data_, q, pinocchio::Convention::WORLD);
  M = data_.M;
  symmetrize_upper(M);
  wheel_matrix(q, A);
  contact_rows(J, h);
}

// Adot v and Jdot v from nonLinearEffects' body velocities v_i and accelerations a_gf,i (with
// gravity: a_gf,0 = -g, so the bias acceleration at qdd = 0 is a_gf,i - oMi^{-1} (-g)):
// * the wheels: Js v = [R v_lin; R w] and dJs v = [R (a_lin + w x v_lin); R alpha] (the
//   LOCAL_WORLD_ALIGNED joint Jacobians and their time variations times v), then
//   Adot v = c dT_c v + s dT_s v + theta' (c T_s v - s T_c v) (WheelRolling.matrix_and_dot);
// * the contacts: Jdot v = n . R (a_lin + alpha x r + w x (v_lin + w x r)), the classical
//   acceleration of the contact point r (in its joint's frame) at qdd = 0.
// The recursive Newton-Euler algorithm at qdd = 0 with spatial vectors in the world frame, on
// the joint placements data.oMi and world motion subspaces data.J that crba (WORLD convention)
// left at this q: ov_i = ov_parent + J_i v_i, oa_i = oa_parent + ov_i x J_i v_i (the subspace
// is constant in the joint's frame, so its world columns move as ov_i x J_i), oa_0 = -g;
// of_i = oI_i oa_i + ov_i x* (oI_i ov_i) with oI_i = oMi . I_i, summed into the parents;
// nle_i = J_i^T of_i. The same sums as pinocchio::nonLinearEffects in other frames (tested to
// round-off), without its joint calculations and placements, which crba has done.
void ConstrainedModel::world_bias(const VectorXd& v, VectorXd& nle) {
  const int nj = model_.njoints;
  oa_[0] = -model_.gravity;
  ov_[0].setZero();
  for (int i = 1; i < nj; ++i) {
    const int j = joint_v_[i];
    const int parent = static_cast<int>(model_.parents[i]);
    const pinocchio::Motion vJ(Eigen::Matrix<double, 6, 1>(data_.J.col(j) * v[j]));
    ov_[i] = ov_[parent] + vJ;
    oa_[i] = oa_[parent] + ov_[i].cross(vJ);
    const pinocchio::Inertia oI = data_.oMi[i].act(model_.inertias[i]);
    of_[i] = oI * oa_[i] + oI.vxiv(ov_[i]);
  }
  for (int i = nj - 1; i >= 1; --i) {
    const int j = joint_v_[i];
    nle[j] = data_.J.col(j).dot(of_[i].toVector());
    const int parent = static_cast<int>(model_.parents[i]);
    if (parent > 0) of_[parent] += of_[i];
  }
}

void ConstrainedModel::world_point(pinocchio::JointIndex j, const Eigen::Vector3d& p,
                                   Eigen::Vector3d& vel, Eigen::Vector3d& acc) const {
  const Eigen::Vector3d wo = ov_[j].angular();
  vel = ov_[j].linear() + wo.cross(p);
  const pinocchio::Motion a = oa_[j] - oa_[0];  // without gravity's offset
  acc = a.linear() + a.angular().cross(p) + wo.cross(vel);
}

void ConstrainedModel::velocity_pass(const VectorXd& q, const VectorXd& v, VectorXd& nle,
                                     VectorXd& Adv, VectorXd& Jdv) {
  ProfScope prof_(kProfDynamics);
  const bool world = world_bias_;
  if (world) {
    world_bias(v, nle);
  } else {
    pinocchio::nonLinearEffects(model_, data_, q, v);
    nle = data_.nle;
  }
  const pinocchio::Motion g0 = -model_.gravity;
  for (int w = 0; w < 2; ++w) {
    const pinocchio::JointIndex j = spec_.wheel_joint_ids[w];
    const pinocchio::SE3& oMi = data_.oMi[j];
    if (world) {  // the joint origin's velocity and classical acceleration, world-aligned
      Eigen::Vector3d vp, ap;
      world_point(j, oMi.translation(), vp, ap);
      jv_.segment<3>(6 * w) = vp;
      jv_.segment<3>(6 * w + 3) = ov_[j].angular();
      djv_.segment<3>(6 * w) = ap;
      djv_.segment<3>(6 * w + 3) = oa_[j].angular() - oa_[0].angular();
      continue;
    }
    const pinocchio::Motion& vj = data_.v[j];
    const pinocchio::Motion aj = data_.a_gf[j] - oMi.actInv(g0);
    const Eigen::Matrix3d& R = oMi.rotation();
    jv_.segment<3>(6 * w) = R * vj.linear();
    jv_.segment<3>(6 * w + 3) = R * vj.angular();
    djv_.segment<3>(6 * w) = R * (aj.linear() + vj.angular().cross(vj.linear()));
    djv_.segment<3>(6 * w + 3) = R * aj.angular();
  }
  tv_.noalias() = K_ * jv_;
  dtv_.noalias() = K_ * djv_;
  const double th = q[spec_.theta_index];
  const double wd = v[spec_.theta_index];
  const double c = std::cos(th), s = std::sin(th);
  for (int i = 0; i < 3; ++i)
    Adv[i] = c * dtv_[i] + s * dtv_[3 + i] + (wd * c) * tv_[3 + i] - (wd * s) * tv_[i];
  for (Index i = 0; i < k_; ++i) {
    const PlaneContactSpec& ct = spec_.contacts[i];
    const pinocchio::Frame& fr = model_.frames[ct.frame_id];
    const pinocchio::JointIndex j = fr.parentJoint;
    const pinocchio::SE3& oMi = data_.oMi[j];
    const Eigen::Vector3d r = fr.placement.translation() + fr.placement.rotation() * ct.point;
    if (world) {  // the contact point's classical acceleration at qdd = 0, world-aligned
      Eigen::Vector3d vr, ar;
      world_point(j, oMi.act(r), vr, ar);
      Jdv[i] = ct.normal.dot(ar);
      continue;
    }
    const pinocchio::Motion& vj = data_.v[j];
    const pinocchio::Motion aj = data_.a_gf[j] - oMi.actInv(g0);
    const Eigen::Vector3d& wl = vj.angular();
    const Eigen::Vector3d acc =
        aj.linear() + aj.angular().cross(r) + wl.cross(vj.linear() + wl.cross(r));
    Jdv[i] = ct.normal.dot(oMi.rotation() * acc);
  }
}

// ConstrainedModel._H, partition mode, with _solve_checked's test on the wheel partition
void ConstrainedModel::null_space(const MatrixXd& A, const MatrixXd& Ad) {
  Terms& t = terms_;
  for (Index j = 0; j < l_; ++j) AD_.col(j) = A.col(spec_.wheel_dependent[j]);
  for (Index j = 0; j < p_; ++j) AI_.col(j) = A.col(spec_.independent[j]);
  luA_.compute(AD_);
  const double maxc = spec_.max_condition;
  double det = std::abs(luA_.matrixLU().diagonal().prod());
  double bound = 1.0;
  for (Index i = 0; i < l_; ++i) bound *= A.row(i).norm();
  bool zero_pivot = false;
  for (Index i = 0; i < l_; ++i) zero_pivot |= luA_.matrixLU()(i, i) == 0.0;
  if (zero_pivot || !(det * maxc > bound)) {
    svdAD_.compute(AD_);
    svdA_.compute(A);
    const double smin = svdAD_.singularValues()[l_ - 1];
    const double cond = smin > 0 ? svdA_.singularValues()[0] / smin
                                 : std::numeric_limits<double>::infinity();
    if (!(cond < maxc))
      throw SingularPartitionError("wheel partition", spec_.wheel_dependent_names, cond, kWheelHint);
  }
  XD_.noalias() = luA_.solve(AI_);
  for (Index i = 0; i < l_; ++i) t.H.row(spec_.wheel_dependent[i]) = -XD_.row(i);
  // Hdot_D = -A_D^{-1} Adot H, Hdot_I = 0
  AdH_.noalias() = Ad * t.H;
  XD_.noalias() = luA_.solve(AdH_);
  for (Index i = 0; i < l_; ++i) t.Hdot.row(spec_.wheel_dependent[i]) = -XD_.row(i);
}

// ConstrainedModel._H's H alone (partition mode), with the wheel-partition screen
void ConstrainedModel::null_space_H(const MatrixXd& A) {
  Terms& t = terms_;
  for (Index j = 0; j < 3; ++j) AD3_.col(j) = A.col(spec_.wheel_dependent[j]);
  for (Index j = 0; j < p_; ++j) AI3_.col(j) = A.col(spec_.independent[j]);
  luA3_.compute(AD3_);
  const double maxc = spec_.max_condition;
  const double det = std::abs(luA3_.matrixLU().diagonal().prod());
  double bound = 1.0;
  for (Index i = 0; i < 3; ++i) bound *= A.row(i).norm();
  bool zero_pivot = false;
  for (Index i = 0; i < 3; ++i) zero_pivot |= luA3_.matrixLU()(i, i) == 0.0;
  if (zero_pivot || !(det * maxc > bound)) {
    AD_ = AD3_;
    svdAD_.compute(AD_);
    svdA_.compute(A);
    const double smin = svdAD_.singularValues()[l_ - 1];
    const double cond = smin > 0 ? svdA_.singularValues()[0] / smin
                                 : std::numeric_limits<double>::infinity();
    if (!(cond < maxc))
      throw SingularPartitionError("wheel partition", spec_.wheel_dependent_names, cond, kWheelHint);
  }
  for (Index j = 0; j < p_; ++j) {  // column by column: fixed-size solves
    const Eigen::Vector3d x = luA3_.solve(Eigen::Vector3d(AI3_.col(j)));
    for (int i = 0; i < 3; ++i) t.H(spec_.wheel_dependent[i], j) = -x[i];
  }
}

// Z = (J1 M1^{-1} J1^T)^{-1} J1 M1^{-1} with M1 = Lc Lc^T, W = Lc^{-1} J1^T, S = W^T W:
// Z = S^{-1} (Lc^{-T} W)^T
void ConstrainedModel::reduced_Z() {
  Terms& t = terms_;
  const Index p = p_, k = k_;
  if (!k) return;
  Lc_ = t.M1;
  if (!dense::cholesky(Lc_.data(), p)) throw SingularKKTError("M1 = H^T M H is not positive definite");
  for (Index j = 0; j < k; ++j) {
    double* w = W_.data() + j * p;
    for (Index i = 0; i < p; ++i) w[i] = t.J1(j, i);
    dense::forward(Lc_.data(), p, w);
  }
  for (Index j = 0; j < k; ++j)
    for (Index i = j; i < k; ++i) {
      const double v = W_.col(i).dot(W_.col(j));
      Sz_(i, j) = v;
      Sz_(j, i) = v;
    }
  Yz_ = W_;
  for (Index j = 0; j < k; ++j) dense::backward(Lc_.data(), p, Yz_.data() + j * p);
  if (k == 1) {
    const double s = Sz_(0, 0);
    if (!(s > 0)) throw SingularKKTError("J1 M1^{-1} J1^T is not positive definite");
    for (Index i = 0; i < p; ++i) t.Z(0, i) = Yz_(i, 0) / s;
    return;
  }
  if (!dense::cholesky(Sz_.data(), k))
    throw SingularKKTError("J1 M1^{-1} J1^T is not positive definite");
  for (Index i = 0; i < p; ++i) {
    for (Index j = 0; j < k; ++j) zk_[j] = Yz_(i, j);
    dense::chol_solve(Sz_.data(), k, zk_.data());
    for (Index j = 0; j < k; ++j) t.Z(j, i) = zk_[j];
  }
}

// The contact partition (ConstrainedModel.evaluate): J1, J1dot, L, Ldot with _solve_checked's
// test, and Z = (J1 M1^{-1} J1^T)^{-1} J1 M1^{-1}; reads terms_.J, Jdot, H, Hdot, M1.
void ConstrainedModel::contact_partition(bool dots, const MatrixXd* J) {
  Terms& t = terms_;
  const Index k = k_, z = p_ - k_;
  if (k) {
    t.J1.noalias() = (J ? *J : t.J) * t.H;
    if (dots) {
      t.J1dot.noalias() = t.Jdot * t.H;
      t.J1dot.noalias() += t.J * t.Hdot;
    }
    for (Index j = 0; j < k; ++j) J2_.col(j) = t.J1.col(spec_.dependent[j]);
    for (Index j = 0; j < z; ++j) Jz_.col(j) = t.J1.col(spec_.motion[j]);
    const double maxc = spec_.max_condition;
    if (k == 1) {
      const double a = J2_(0, 0);
      const double scale = t.J1.row(0).norm();
      if (!(std::abs(a) * maxc > scale))
        throw SingularPartitionError(
            "contact partition", spec_.dependent_names,
            a == 0 ? std::numeric_limits<double>::infinity() : scale / std::abs(a), kContactHint);
      XL_ = Jz_ / a;
      for (Index j = 0; j < z; ++j) t.L(spec_.dependent[0], j) = -XL_(0, j);
      if (dots) {
        J1dL_.noalias() = t.J1dot * t.L;
        for (Index j = 0; j < z; ++j) t.Ldot(spec_.dependent[0], j) = -J1dL_(0, j) / a;
      }
    } else {
      luJ2_.compute(J2_);
      double det = std::abs(luJ2_.matrixLU().diagonal().prod());
      double bound = 1.0;
      for (Index i = 0; i < k; ++i) bound *= t.J1.row(i).norm();
      bool zero_pivot = false;
      for (Index i = 0; i < k; ++i) zero_pivot |= luJ2_.matrixLU()(i, i) == 0.0;
      if (zero_pivot || !(det * maxc > bound)) {
        svdJ2_.compute(J2_);
        svdJ1_.compute(t.J1);
        const double smin = svdJ2_.singularValues()[k - 1];
        const double cond = smin > 0 ? svdJ1_.singularValues()[0] / smin
                                     : std::numeric_limits<double>::infinity();
        if (!(cond < maxc))
          throw SingularPartitionError("contact partition", spec_.dependent_names, cond,
                                       kContactHint);
      }
      XL_.noalias() = luJ2_.solve(Jz_);
      for (Index i = 0; i < k; ++i) t.L.row(spec_.dependent[i]) = -XL_.row(i);
      if (dots) {
        J1dL_.noalias() = t.J1dot * t.L;
        XL_.noalias() = luJ2_.solve(J1dL_);
        for (Index i = 0; i < k; ++i) t.Ldot.row(spec_.dependent[i]) = -XL_.row(i);
      }
    }
    // Z = (J1 M1^{-1} J1^T)^{-1} J1 M1^{-1}, through Cholesky factors (LAPACK posv in Python)
    if (!dots) {
      reduced_Z();
      return;
    }
    llt1_.compute(t.M1);
    if (llt1_.info() != Eigen::Success)
      throw SingularKKTError("M1 = H^T M H is not positive definite");
    M1iJ1T_ = t.J1.transpose();
    llt1_.solveInPlace(M1iJ1T_);
    S_.noalias() = t.J1 * M1iJ1T_;
    llt2_.compute(S_);
    if (llt2_.info() != Eigen::Success)
      throw SingularKKTError("J1 M1^{-1} J1^T is not positive definite");
    t.Z = M1iJ1T_.transpose();
    llt2_.solveInPlace(t.Z);
  }
}

const Terms& ConstrainedModel::evaluate(const VecRef& q, const VecRef& v) {
  ProfScope prof_(kProfTerms);
  check_sizes(q, v);
  Terms& t = terms_;
  t.q = q;
  t.v = v;
  // KinematicState(dynamics=True)
  pinocchio::crba(model_, data_, t.q);
  t.M = data_.M;
  symmetrize_upper(t.M);
  pinocchio::computeCoriolisMatrix(model_, data_, t.q, t.v);
  t.C = data_.C;
  pinocchio::computeGeneralizedGravity(model_, data_, t.q);
  t.G = data_.g;
  pinocchio::computeJointJacobiansTimeVariation(model_, data_, t.q, t.v);
  pinocchio::updateFramePlacements(model_, data_);

  wheel_terms(t.q, t.v, t.A, t.Adot);
  contact_terms(t.v, t.h, t.J, t.Jdot);
  null_space(t.A, t.Adot);

  MH_.noalias() = t.M * t.H;
  t.M1.noalias() = t.H.transpose() * MH_;
  MHdCH_.noalias() = t.M * t.Hdot;
  MHdCH_.noalias() += t.C * t.H;
  t.C1.noalias() = t.H.transpose() * MHdCH_;
  t.G1.noalias() = t.H.transpose() * t.G;
  t.B1.noalias() = t.H.transpose() * spec_.B;
  for (Index j = 0; j < p_; ++j) t.eta_dot[j] = t.v[spec_.independent[j]];

  contact_partition();
  const Index z = p_ - k_;
  t.Cbar.noalias() = t.M1 * t.Ldot;
  t.Cbar.noalias() += t.C1 * t.L;
  for (Index j = 0; j < z; ++j) t.zeta_dot[j] = t.eta_dot[spec_.motion[j]];
  LtM1_.noalias() = t.L.transpose() * t.M1;
  t.M_L.noalias() = LtM1_ * t.L;
  t.C_L.noalias() = t.L.transpose() * t.Cbar;
  t.G_L.noalias() = t.L.transpose() * t.G1;
  // the laws' product (evaluate_control's CG1), here as ModelTerms has it: Cbar zeta_dot + G1
  t.CG1.noalias() = t.Cbar * t.zeta_dot;
  t.CG1 += t.G1;
  return t;
}

namespace {

void check_kkt_inputs(Index n, Index m, const VecRef& tau, const VectorXd* disturbance) {
  if (tau.size() != m) {
    std::ostringstream s;
    s << "tau must have m = " << m << " entries, got " << tau.size();
    throw std::invalid_argument(s.str());
  }
  if (disturbance && disturbance->size() != n)
    throw std::invalid_argument("the disturbance must have nv entries");
}

}  // namespace

// [[M, -Abar^T], [Abar, 0]] factorized (KKTStep.__init__); keeps A and J for project()
void ConstrainedModel::factorize(const MatrixXd& M, const MatrixXd& A, const MatrixXd& J) {
  ProfScope prof_(kProfKKT);
  if (!solver_.factor(M, A, J))
    throw SingularKKTError("singular KKT matrix: the constraints are dependent or M is singular");
}

void ConstrainedModel::apply_B(const VecRef& tau, double* out) const {
  if (!B_row_.empty()) {
    for (Index i = 0; i < n_; ++i) out[i] = 0.0;
    for (Index j = 0; j < m_; ++j) out[B_row_[j]] += tau[j];
    return;
  }
  Eigen::Map<VectorXd> o(out, n_);
  o.noalias() = spec_.B * tau;
}

// the right-hand side of ConstrainedModel.kkt_step at kkt_'s (q, v) and the solve
void ConstrainedModel::solve_dynamics(const VecRef& tau, const VectorXd* disturbance, double a) {
  ProfScope prof_(kProfKKT);
  KKTStep& s = kkt_;
  const Index n = n_, l = l_, k = k_;
  apply_B(tau, ftmp_.data());
  ftmp_ -= s.nle;
  if (disturbance) ftmp_ -= *disturbance;
  s.Av.noalias() = s.A * s.v;
  gtmp_.head(l) = -s.Adv - a * s.Av;
  if (k) {
    s.Jv.noalias() = s.J * s.v;
    gtmp_.tail(k) = -s.Jdv - (2 * a) * s.Jv - (a * a) * s.h;
  }
  solver_.solve(ftmp_.data(), gtmp_.data(), s.qdd.data(), sol_.data());
  s.lambda_n = sol_.head(l);
  s.lambda_h = sol_.segment(l, k);
  s.valid = true;
  (void)n;
}

const KKTStep& ConstrainedModel::kkt(const VecRef& q, const VecRef& v, const VecRef& tau,
                                     const VectorXd* disturbance, double a) {
  check_sizes(q, v);
  check_kkt_inputs(n_, m_, tau, disturbance);
  KKTStep& s = kkt_;
  s.valid = false;
  s.contact = true;
  s.q = q;
  s.v = v;
  mass_pass(s.q, s.M, s.A, s.J, s.h);
  factorize(s.M, s.A, s.J);
  velocity_pass(s.q, s.v, s.nle, s.Adv, s.Jdv);
  solve_dynamics(tau, disturbance, a);
  return s;
}

const KKTStep& ConstrainedModel::kkt_projected(const VecRef& q, const VecRef& v, const VecRef& tau,
                                               const VectorXd* disturbance, double a) {
  check_sizes(q, v);
  check_kkt_inputs(n_, m_, tau, disturbance);
  KKTStep& s = kkt_;
  s.valid = false;
  s.contact = true;
  s.q = q;
  // KinematicState(q, 0, dynamics="mass"): M, A, J at q, the factorization
  mass_pass(s.q, s.M, s.A, s.J, s.h);
  factorize(s.M, s.A, s.J);
  s.valid = true;
  // KKTStep.project
  project(v, s.v);
  // KinematicState(q, v_projected, dynamics="nle")
  velocity_pass(s.q, s.v, s.nle, s.Adv, s.Jdv);
  solve_dynamics(tau, disturbance, a);
  return s;
}

// t.v <- H L zeta_dot with zeta_dot = t.v[ind[motion]], at the H and L of the last
// null_space_H / contact_partition (sensors.py's projected_velocity: t.H @ (t.L @ zeta_dot))
void ConstrainedModel::partition_velocity() {
  Terms& t = terms_;
  const Index z = p_ - k_;
  for (Index j = 0; j < z; ++j) t.zeta_dot[j] = t.v[spec_.independent[spec_.motion[j]]];
  ptmp_.noalias() = t.L * t.zeta_dot;
  t.v.noalias() = t.H * ptmp_;
}

void ConstrainedModel::velocity_from_measured(const VecRef& q, const VecRef& v, VecOut out) {
  check_sizes(q, v);
  if (out.size() != n_) throw std::invalid_argument("out must have nv entries");
  out = evaluate_control(q, v, 0, nullptr, true).v;
}

const Terms& ConstrainedModel::evaluate_control(const VecRef& q, const VecRef& v, int needs,
                                                const KKTStep* shared, bool project_v) {
  ProfScope prof_(kProfTerms);
  check_sizes(q, v);
  if (project_v && shared)
    throw std::invalid_argument("evaluate_control: a projected velocity shares no KKT step");
  Terms& t = terms_;
  t.q = q;
  t.v = v;
  // M, nle, A, Adv, J, Jdv: the terms' own, or the shared step's read where they are (no copy)
  const MatrixXd* Mp = &t.M;
  const VectorXd* nlep = &t.nle;
  const MatrixXd* Ap = &t.A;
  const VectorXd* Advp = &t.Adv;
  const MatrixXd* Jp = &t.J;
  const VectorXd* Jdvp = &t.Jdv;
  if (project_v) {
    // the terms at q first (the partitions below), then every velocity term at v_hat
    mass_pass(t.q, t.M, t.A, t.J, t.h);
  } else if (shared) {
    if (shared->M.rows() != n_ || shared->J.rows() != k_)
      throw std::invalid_argument("evaluate_control: the shared KKT step has other sizes");
    Mp = &shared->M;
    nlep = &shared->nle;
    Ap = &shared->A;
    Advp = &shared->Adv;
    Jp = &shared->J;
    Jdvp = &shared->Jdv;
  } else {
    mass_pass(t.q, t.M, t.A, t.J, t.h);
    velocity_pass(t.q, t.v, t.nle, t.Adv, t.Jdv);
  }
  if (needs & kNeedGravity) {
    pinocchio::computeGeneralizedGravity(model_, data_, t.q);
    t.G = data_.g;
  }
  null_space_H(*Ap);
  // M1 = H^T M H with H's identity rows: (M H)_j = M_{:, ind_j} + sum_r M_{:, dep_r} H_{dep_r, j}
  const std::vector<int>& ind = spec_.independent;
  const std::vector<int>& dep = spec_.wheel_dependent;
  for (Index j = 0; j < p_; ++j) {
    MH_.col(j) = Mp->col(ind[j]);
    for (int r = 0; r < 3; ++r) MH_.col(j) += t.H(dep[r], j) * Mp->col(dep[r]);
  }
  for (Index j = 0; j < p_; ++j)
    for (Index i = 0; i < p_; ++i) {
      double x = MH_(ind[i], j);
      for (int r = 0; r < 3; ++r) x += t.H(dep[r], i) * MH_(dep[r], j);
      t.M1(i, j) = x;
    }
  if (!B_row_.empty())
    for (Index j = 0; j < m_; ++j) t.B1.col(j) = t.H.row(B_row_[j]).transpose();
  else
    t.B1.noalias() = t.H.transpose() * spec_.B;
  contact_partition(false, Jp);
  if (project_v) {  // v_hat = H L zeta_dot at q, then the velocity terms there
    partition_velocity();
    velocity_pass(t.q, t.v, t.nle, t.Adv, t.Jdv);
  }
  for (Index j = 0; j < p_; ++j) t.eta_dot[j] = t.v[spec_.independent[j]];
  const Index z = p_ - k_;
  for (Index j = 0; j < z; ++j) t.zeta_dot[j] = t.eta_dot[spec_.motion[j]];
  if (needs & kNeedCG1) {
    // Hdot eta_dot: rows dep -A_D^{-1} Adot H eta_dot = -A_D^{-1} Adot v, rows ind 0
    t.hd.setZero();
    const Eigen::Vector3d xa = luA3_.solve(Eigen::Vector3d(*Advp));
    for (Index i = 0; i < 3; ++i) t.hd[spec_.wheel_dependent[i]] = -xa[i];
    // Ldot zeta_dot: rows di -J2^{-1} J1dot L zeta_dot = -J2^{-1} (Jdot v + J Hdot eta_dot)
    t.ld.setZero();
    if (k_) {
      ktmp_.noalias() = *Jp * t.hd;
      ktmp_ += *Jdvp;
      if (k_ == 1) {
        t.ld[spec_.dependent[0]] = -ktmp_[0] / J2_(0, 0);
      } else {
        gtmp_.head(k_).noalias() = luJ2_.solve(ktmp_);
        for (Index i = 0; i < k_; ++i) t.ld[spec_.dependent[i]] = -gtmp_[i];
      }
    }
    // drift = H Ldot zeta_dot + Hdot eta_dot; Cbar zeta_dot + G1 = H^T (M drift + nle)
    t.drift = t.hd;
    for (Index j = 0; j < p_; ++j) t.drift[ind[j]] += t.ld[j];
    for (int r = 0; r < 3; ++r) t.drift[dep[r]] += t.H.row(dep[r]).dot(t.ld);
    ntmp_ = *nlep;
    ntmp_.noalias() += *Mp * t.drift;
    for (Index i = 0; i < p_; ++i) {
      double x = ntmp_[ind[i]];
      for (int r = 0; r < 3; ++r) x += t.H(dep[r], i) * ntmp_[dep[r]];
      t.CG1[i] = x;
    }
  }
  if (needs & kNeedML) {
    LtM1_.noalias() = t.L.transpose() * t.M1;
    t.M_L.noalias() = LtM1_ * t.L;
  }
  if (needs & kNeedGravity) {
    t.G1.noalias() = t.H.transpose() * t.G;
    t.G_L.noalias() = t.L.transpose() * t.G1;
  }
  return t;
}

void ConstrainedModel::project(const VecRef& v, VecOut out) {
  ProfScope prof_(kProfKKT);
  if (!kkt_.valid) throw std::logic_error("project() needs a kkt() first (its factorization)");
  if (v.size() != n_ || out.size() != n_) throw std::invalid_argument("v must have nv entries");
  const Index l = l_, k = k_;
  if (!kkt_.contact) {  // the wheels-only factorization of kkt_free: onto {A v = 0}
    gtmp_.head(l).noalias() = -kkt_.A * v;
    solver_free_.solve(nullptr, gtmp_.data(), ntmp_.data(), nullptr);
    vtmp_ = v;
    out = vtmp_ + ntmp_;
    return;
  }
  gtmp_.head(l).noalias() = -kkt_.A * v;  // the rows factorized (kkt_.A, J change only with q)
  if (k) gtmp_.tail(k).noalias() = -kkt_.J * v;
  solver_.solve(nullptr, gtmp_.data(), ntmp_.data(), nullptr);
  vtmp_ = v;
  out = vtmp_ + ntmp_;
}

void ConstrainedModel::acceleration_change(const VecRef& dtau, VecOut out) {
  ProfScope prof_(kProfKKT);
  if (!kkt_.valid)
    throw std::logic_error("acceleration_change() needs a kkt() first (its factorization)");
  if (dtau.size() != m_ || out.size() != n_)
    throw std::invalid_argument("dtau must have m entries and out nv entries");
  apply_B(dtau, ftmp_.data());
  (kkt_.contact ? solver_ : solver_free_).solve(ftmp_.data(), nullptr, ntmp_.data(), nullptr);
  out = ntmp_;
}

// -- the contact model's needs (contact.hpp) --------------------------------------------------

// the right-hand side of kkt_step(contact=False) at kkt_'s (q, v) and the solve: the wheel rows
// only; h and J v are still reported
void ConstrainedModel::solve_free(const VecRef& tau, const VectorXd* disturbance, double a) {
  ProfScope prof_(kProfKKT);
  KKTStep& s = kkt_;
  const Index l = l_, k = k_;
  apply_B(tau, ftmp_.data());
  ftmp_ -= s.nle;
  if (disturbance) ftmp_ -= *disturbance;
  s.Av.noalias() = s.A * s.v;
  if (k) s.Jv.noalias() = s.J * s.v;
  gtmp_.head(l) = -s.Adv - a * s.Av;
  solver_free_.solve(ftmp_.data(), gtmp_.data(), s.qdd.data(), sol_.data());
  s.lambda_n = sol_.head(l);
  s.lambda_h.setZero();
  s.valid = true;
}

const KKTStep& ConstrainedModel::kkt_free(const VecRef& q, const VecRef& v, const VecRef& tau,
                                          const VectorXd* disturbance, double a) {
  check_sizes(q, v);
  check_kkt_inputs(n_, m_, tau, disturbance);
  KKTStep& s = kkt_;
  s.valid = false;
  s.contact = false;
  s.q = q;
  s.v = v;
  // KinematicState(q, v, dynamics="kkt"): M, A, J, h at q; the wheels-only factorization
  mass_pass(s.q, s.M, s.A, s.J, s.h);
  if (!solver_free_.factor(s.M, s.A, J0_))
    throw SingularKKTError("singular KKT matrix: the constraints are dependent or M is singular");
  velocity_pass(s.q, s.v, s.nle, s.Adv, s.Jdv);
  solve_free(tau, disturbance, a);
  return s;
}

const KKTStep& ConstrainedModel::kkt_free_projected(const VecRef& q, const VecRef& v,
                                                    const VecRef& tau,
                                                    const VectorXd* disturbance, double a) {
  check_sizes(q, v);
  check_kkt_inputs(n_, m_, tau, disturbance);
  KKTStep& s = kkt_;
  s.valid = false;
  s.contact = false;
  s.q = q;
  // KinematicState(q, 0, dynamics="mass"): M, A at q, KKTStep(M, A, J[:0])
  mass_pass(s.q, s.M, s.A, s.J, s.h);
  if (!solver_free_.factor(s.M, s.A, J0_))
    throw SingularKKTError("singular KKT matrix: the constraints are dependent or M is singular");
  s.valid = true;
  project(v, s.v);  // onto {A v = 0} (kkt_.contact is false)
  // KinematicState(q, v_projected, dynamics="nle")
  velocity_pass(s.q, s.v, s.nle, s.Adv, s.Jdv);
  solve_free(tau, disturbance, a);
  return s;
}

void ConstrainedModel::kkt_solve(const Eigen::Ref<const MatrixXd>& rhs, Eigen::Ref<MatrixXd> out) {
  ProfScope prof_(kProfKKT);
  if (!kkt_.valid) throw std::logic_error("kkt_solve() needs a kkt() first (its factorization)");
  const Index N = kkt_size();
  if (rhs.rows() != N || out.rows() != N || rhs.cols() != out.cols() || rhs.cols() < 1) {
    std::ostringstream e;
    e << "kkt_solve: rhs and out must both be (" << N << ", c) with c >= 1 (the last "
      << "factorization's rows), got (" << rhs.rows() << ", " << rhs.cols() << ") and ("
      << out.rows() << ", " << out.cols() << ")";
    throw std::invalid_argument(e.str());
  }
  KKTSolver& sv = kkt_.contact ? solver_ : solver_free_;
  const Index n = n_;
  for (Index j = 0; j < rhs.cols(); ++j) {
    const double* f = rhs.col(j).data();
    double* x = out.col(j).data();
    sv.solve(f, f + n, x, x + n);
  }
}

void ConstrainedModel::contact_jacobian(Index i, Eigen::Ref<MatrixXd> Jc, Eigen::Matrix3d& R) {
  if (i < 0 || i >= k_) throw std::out_of_range("contact index out of range");
  if (Jc.rows() != 3 || Jc.cols() != n_)
    throw std::invalid_argument("contact_jacobian: Jc must be (3, nv)");
  const PlaneContactSpec& c = spec_.contacts[i];
  const pinocchio::Frame& fr = model_.frames[c.frame_id];
  Jc6_.setZero();  // the getter adds into its output
  pinocchio::getFrameJacobian(model_, data_, c.frame_id, pinocchio::LOCAL_WORLD_ALIGNED, Jc6_);
  const pinocchio::SE3 oMf = data_.oMi[fr.parentJoint] * fr.placement;
  R = oMf.rotation();
  Jc = Jc6_.topRows<3>();
  if (c.point.any()) {
    // Jc -= [rp]x J_w with rp = R point (plant/contact.py _friction)
    const Eigen::Vector3d rp = R * c.point;
    Eigen::Matrix3d S;
    S << 0.0, -rp[2], rp[1], rp[2], 0.0, -rp[0], -rp[1], rp[0], 0.0;
    Jc.noalias() -= S * Jc6_.bottomRows<3>();
  }
}

const MatrixXd& ConstrainedModel::mass_matrix(const VecRef& q) {
  if (q.size() != n_) throw std::invalid_argument("q must have nv entries");
  qb_ = q;
  pinocchio::crba(model_, data_, qb_, pinocchio::Convention::WORLD);
  Mq_ = data_.M;
  symmetrize_upper(Mq_);
  return Mq_;
}

Eigen::Vector3d ConstrainedModel::contact_position(Index i) const {
  if (i < 0 || i >= k_) throw std::out_of_range("contact index out of range");
  const auto& c = spec_.contacts[i];
  const pinocchio::Frame& fr = model_.frames[c.frame_id];
  const pinocchio::SE3 oMf = data_.oMi[fr.parentJoint] * fr.placement;
  return oMf.translation() + oMf.rotation() * c.point;
}

void ConstrainedModel::pinocchio_calls(const VecRef& q_, const VecRef& v_, int what, int needs) {
  check_sizes(q_, v_);
  VectorXd& q = qb_;
  VectorXd& v = vb_;
  q = q_;
  v = v_;
  if (what == 4) {  // the gravity alone (evaluate_control's with a shared KKT step)
    pinocchio::computeGeneralizedGravity(model_, data_, q);
    return;
  }
  auto getters = [&](bool dot) {
    for (int w = 0; w < 2; ++w) {
      J6_.setZero();
      pinocchio::getJointJacobian(model_, data_, spec_.wheel_joint_ids[w],
                                  pinocchio::LOCAL_WORLD_ALIGNED, J6_);
      if (dot) {
        dJ6_.setZero();
        pinocchio::getJointJacobianTimeVariation(model_, data_, spec_.wheel_joint_ids[w],
                                                 pinocchio::LOCAL_WORLD_ALIGNED, dJ6_);
      }
    }
    for (Index i = 0; i < k_; ++i) {
      J6_.setZero();
      pinocchio::getFrameJacobian(model_, data_, spec_.contacts[i].frame_id,
                                  pinocchio::LOCAL_WORLD_ALIGNED, J6_);
      if (dot) {
        dJ6_.setZero();
        pinocchio::getFrameJacobianTimeVariation(model_, data_, spec_.contacts[i].frame_id,
                                                 pinocchio::LOCAL_WORLD_ALIGNED, dJ6_);
      }
    }
  };
  if (what == 0) {
    pinocchio::crba(model_, data_, q);
    pinocchio::computeCoriolisMatrix(model_, data_, q, v);
    pinocchio::computeGeneralizedGravity(model_, data_, q);
    pinocchio::computeJointJacobiansTimeVariation(model_, data_, q, v);
    pinocchio::updateFramePlacements(model_, data_);
    getters(true);
    return;
  }
  pinocchio::crba(model_, data_, q, pinocchio::Convention::WORLD);
  getters(false);
  // the step's nle comes from world_bias (ours, on crba's kinematics) where the joints allow
  if (!world_bias_) pinocchio::nonLinearEffects(model_, data_, q, v);
  if (what == 3 && (needs & kNeedGravity)) pinocchio::computeGeneralizedGravity(model_, data_, q);
}

}  // namespace mobman
