// mobman_pin._core: nanobind bindings of the compiled engine (src/mobman/). Import it through
// mobman_pin.sim._engine, which checks the pin version first.
#include <algorithm>
#include <chrono>
#include <optional>
#include <string>
#include <vector>

#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/unique_ptr.h>
#include <nanobind/stl/array.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <pinocchio/config.hpp>

#include "mobman/constrained_model.hpp"
#include "mobman/engine.hpp"
#include "mobman/model_io.hpp"
#include "mobman/profile.hpp"

namespace nb = nanobind;
using namespace nb::literals;
using mobman::ConstrainedModel;
using mobman::MatrixXd;
using mobman::VectorXd;
using Eigen::Index;

namespace {

using VecIn = Eigen::Ref<const VectorXd>;

// A new numpy array holding a copy of an Eigen vector or matrix (column-major), owned by a
// capsule: no Python-level copy call (nb::cast with rv_policy::copy goes through
// numpy.copy, about 3 us an array; this is a few hundred ns).
template <typename T>
nb::object copy(const Eigen::MatrixBase<T>& x) {
  using Scalar = typename T::Scalar;
  using Plain = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  Plain* p = new Plain(x);
  nb::capsule owner(p, [](void* q) noexcept { delete static_cast<Plain*>(q); });
  if (T::ColsAtCompileTime == 1) {
    size_t shape[1] = {static_cast<size_t>(p->rows())};
    return nb::ndarray<nb::numpy, Scalar>(p->data(), 1, shape, owner).cast();
  }
  size_t shape[2] = {static_cast<size_t>(p->rows()), static_cast<size_t>(p->cols())};
  int64_t strides[2] = {1, static_cast<int64_t>(p->rows())};
  return nb::ndarray<nb::numpy, Scalar>(p->data(), 2, shape, owner, strides).cast();
}

// 1-D float64 arrays handed in from Python without a copy (C-contiguous, on the CPU)
using In1 = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

Eigen::Map<const VectorXd> as_vec(const In1& a) {
  return Eigen::Map<const VectorXd>(a.data(), static_cast<Index>(a.shape(0)));
}

// Writes the blocks one after another into out (each row-major: a matrix (r, c) is r rows of c
// values, numpy's order), checking out's size first. The Python side makes views into it
// (mobman_pin/sim/compiled.py): it hands a buffer that nothing else holds (a fresh one, or its
// last one when no object refers to it any more), kept read-only for Python, hence const here.
template <typename... T>
void pack_into(const In1& out, const char* what, const T&... xs) {
  const size_t total = (static_cast<size_t>(xs.size()) + ... + size_t(0));
  if (out.shape(0) != total)
    throw std::invalid_argument(std::string(what) + ": out must have " + std::to_string(total) +
                                " values, got " + std::to_string(out.shape(0)));
  double* p = const_cast<double*>(out.data());
  auto put = [&p](const auto& x) {
    using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
    Eigen::Map<RowMajor>(p, x.rows(), x.cols()) = x;
    p += x.size();
  };
  (put(xs), ...);
}

nb::dict terms_dict(const mobman::Terms& t) {
  nb::dict d;
  d["q"] = copy(t.q);
  d["v"] = copy(t.v);
  d["M"] = copy(t.M);
  d["C"] = copy(t.C);
  d["G"] = copy(t.G);
  d["A"] = copy(t.A);
  d["Adot"] = copy(t.Adot);
  d["h"] = copy(t.h);
  d["J"] = copy(t.J);
  d["Jdot"] = copy(t.Jdot);
  d["H"] = copy(t.H);
  d["Hdot"] = copy(t.Hdot);
  d["J1"] = copy(t.J1);
  d["J1dot"] = copy(t.J1dot);
  d["L"] = copy(t.L);
  d["Ldot"] = copy(t.Ldot);
  d["M1"] = copy(t.M1);
  d["C1"] = copy(t.C1);
  d["G1"] = copy(t.G1);
  d["B1"] = copy(t.B1);
  d["Cbar"] = copy(t.Cbar);
  d["Z"] = copy(t.Z);
  d["eta_dot"] = copy(t.eta_dot);
  d["zeta_dot"] = copy(t.zeta_dot);
  d["M_L"] = copy(t.M_L);
  d["C_L"] = copy(t.C_L);
  d["G_L"] = copy(t.G_L);
  return d;
}

// Seconds per call of `kind`, looped `count` times in C++ (benchmarks; the malloc-count test).
double time_calls(ConstrainedModel& self, const std::string& kind, const VecIn& q, const VecIn& v,
                  const VecIn& tau, double baumgarte, long count) {
  if (count < 1) throw std::invalid_argument("count must be >= 1");
  VectorXd out = VectorXd::Zero(self.n());
  VectorXd dtau = VectorXd::Constant(self.m(), 0.1);
  int which = -1;
  const char* names[] = {"evaluate", "kkt", "kkt_project", "kkt_step", "pinocchio_evaluate",
                         "pinocchio_kkt"};
  for (int i = 0; i < 6; ++i)
    if (kind == names[i]) which = i;
  if (which < 0)
    throw std::invalid_argument("kind must be evaluate, kkt, kkt_project, kkt_step, "
                                "pinocchio_evaluate or pinocchio_kkt, got '" + kind + "'");
  auto t0 = std::chrono::steady_clock::now();
  for (long i = 0; i < count; ++i) {
    switch (which) {
      case 0: self.evaluate(q, v); break;
      case 1: self.kkt(q, v, tau, nullptr, baumgarte); break;
      case 2:
        self.kkt(q, v, tau, nullptr, baumgarte);
        self.project(v, out);
        break;
      case 3:  // what a closed-loop step needs from the model: kkt, project, acceleration change
        self.kkt(q, v, tau, nullptr, baumgarte);
        self.project(v, out);
        self.acceleration_change(dtau, out);
        break;
      case 4: self.pinocchio_calls(q, v, 0); break;
      default: self.pinocchio_calls(q, v, 1); break;
    }
  }
  auto t1 = std::chrono::steady_clock::now();
  return std::chrono::duration<double>(t1 - t0).count() / static_cast<double>(count);
}


// ---------------------------------------------------------------------------------------------
// the closed loop (mobman::ClosedLoop), driven by mobman_pin/sim/compiled.py

using Table = nb::ndarray<const double, nb::c_contig, nb::device::cpu>;
using OutF = nb::ndarray<double, nb::c_contig, nb::device::cpu>;
using OutB = nb::ndarray<bool, nb::c_contig, nb::device::cpu>;

VectorXd vec_item(const nb::dict& d, const char* key) {
  if (!d.contains(key)) throw std::invalid_argument(std::string("missing key '") + key + "'");
  return nb::cast<VectorXd>(d[key]);
}

double num_item(const nb::dict& d, const char* key) {
  if (!d.contains(key)) throw std::invalid_argument(std::string("missing key '") + key + "'");
  return nb::cast<double>(d[key]);
}

template <size_t N>
void fixed_item(const nb::dict& d, const char* key, double (&out)[N]) {
  const VectorXd x = vec_item(d, key);
  if (x.size() != static_cast<Index>(N))
    throw std::invalid_argument(std::string("gain ") + key + ": expected " + std::to_string(N) +
                                " values, got " + std::to_string(x.size()));
  for (size_t i = 0; i < N; ++i) out[i] = x[i];
}

mobman::HybridController controller_from(const nb::dict& c) {
  mobman::HybridController h;
  const std::string motion = nb::cast<std::string>(c["motion"]);
  const std::string force = nb::cast<std::string>(c["force"]);
  const std::string drive = nb::cast<std::string>(c["drive"]);
  nb::dict g = nb::cast<nb::dict>(c["gains"]);
  if (motion == "passivity" || motion == "robust") {
    h.motion = motion == "robust" ? mobman::MotionKind::Robust : mobman::MotionKind::Passivity;
    h.g.K_p = vec_item(g, "K_p");
    h.g.k_zeta = vec_item(g, "k_zeta");
    h.g.K_i = vec_item(g, "K_i");
    if (motion == "robust") {
      fixed_item(g, "c", h.g.c);
      h.g.W = vec_item(g, "W");
      h.g.rho = num_item(g, "rho");
    }
  } else if (motion == "computed_torque") {
    h.motion = mobman::MotionKind::ComputedTorque;
    h.g.K_pp = vec_item(g, "K_pp");
    h.g.K_v = vec_item(g, "K_v");
  } else if (motion == "pd") {
    h.motion = mobman::MotionKind::PD;
    h.g.K_p = vec_item(g, "K_p");
    h.g.K_v = vec_item(g, "K_v");
  } else {
    throw std::invalid_argument("unknown motion law '" + motion + "'");
  }
  h.g.K_f = vec_item(g, "K_f");
  if (force == "nominal" || force == "boundary_layer") {
    h.force = force == "nominal" ? mobman::ForceKind::Nominal : mobman::ForceKind::BoundaryLayer;
    h.g.K_fI = vec_item(g, "K_fI");
    if (force == "boundary_layer") {
      fixed_item(g, "chi", h.g.chi);
      h.g.kappa_f = num_item(g, "kappa_f");
    }
  } else if (force == "printed") {
    h.force = mobman::ForceKind::Printed;
    fixed_item(g, "c_force", h.g.c_force);
  } else {
    throw std::invalid_argument("unknown force law '" + force + "'");
  }
  if (drive == "robust") h.drive = mobman::DriveLoop::Robust;
  else if (drive == "p") h.drive = mobman::DriveLoop::P;
  else if (drive == "pi") h.drive = mobman::DriveLoop::PI;
  else if (drive == "voltage") h.drive = mobman::DriveLoop::Voltage;
  else throw std::invalid_argument("unknown current loop '" + drive + "'");
  h.g.K_d = vec_item(g, "K_d");
  h.g.tau_filter = num_item(g, "tau_filter");
  fixed_item(g, "alpha", h.g.alpha);
  if (drive == "pi") h.g.K_iI = vec_item(g, "K_iI");
  h.g.has_schedule = nb::cast<bool>(c["schedule"]);
  if (h.g.has_schedule) {
    h.g.delta_a = num_item(g, "delta_a");
    h.g.delta_b = num_item(g, "delta_b");
    h.g.delta_c = num_item(g, "delta_c");
  }
  nb::dict mot = nb::cast<nb::dict>(c["motors"]);
  h.mot.L_a = vec_item(mot, "L_a");
  h.mot.R_a = vec_item(mot, "R_a");
  h.mot.K_e = vec_item(mot, "K_e");
  h.mot.K_N = vec_item(mot, "K_N");
  h.mot.G_r = vec_item(mot, "G_r");
  if (mot.contains("v_max")) h.mot.v_max = vec_item(mot, "v_max");  // empty: no limit
  h.motor_q_index = nb::cast<std::vector<int>>(c["motor_q_index"]);
  h.zeta_q_index = nb::cast<std::vector<int>>(c["zeta_q_index"]);
  return h;
}

// The Python-side object: the ClosedLoop and the Python objects whose memory it reads.
struct PyClosedLoop {
  nb::object plant_ref, nominal_ref;
  std::unique_ptr<mobman::ClosedLoop> loop;
  nb::list keep;  // the tables and log arrays
  Index n = 0, m = 0, k = 0, nz = 0, l = 0;
  long n_steps = 0;
};

const double* table_ptr(const Table& a, size_t rows, size_t cols, const char* name) {
  const bool ok = (a.ndim() == 2 && a.shape(0) == rows && a.shape(1) == cols) ||
                  (a.ndim() == 1 && cols == 1 && a.shape(0) == rows) || rows * cols == 0;
  if (!ok)
    throw std::invalid_argument(std::string(name) + ": expected a C-contiguous (" +
                                std::to_string(rows) + ", " + std::to_string(cols) +
                                ") float64 array");
  return a.data();
}

template <class A>
auto* out_ptr(nb::dict& logs, const char* name, size_t rows, size_t cols, bool optional = false) {
  using T = std::remove_const_t<typename A::Scalar>;
  if (!logs.contains(name)) {
    if (optional) return static_cast<T*>(nullptr);
    throw std::invalid_argument(std::string("logs: missing '") + name + "'");
  }
  A a = nb::cast<A>(logs[name]);
  size_t size = 1;
  for (size_t i = 0; i < a.ndim(); ++i) size *= a.shape(i);
  if (a.ndim() < 1 || a.shape(0) != rows || size != rows * cols)
    throw std::invalid_argument(std::string("logs['") + name + "']: expected a C-contiguous (" +
                                std::to_string(rows) + ", " + std::to_string(cols) + ") array");
  return static_cast<T*>(a.data());
}

}  // namespace

// the contact model's event as plant/contact.py's dict (bindings_contact.cpp)
nb::dict contact_event_dict(const mobman::ContactEvent& e);

NB_MODULE(_core, m) {
  { void bind_contact(nb::module_&); bind_contact(m); }  // bindings_contact.cpp: the contact model
  m.doc() = "mobman-pin's compiled engine (C++ on Pinocchio's library); use mobman_pin.sim._engine.";
  m.attr("PINOCCHIO_VERSION") = PINOCCHIO_VERSION;  // the Pinocchio headers compiled against

  nb::register_exception_translator([](const std::exception_ptr& p, void*) {
    try {
      std::rethrow_exception(p);
    } catch (const mobman::SingularPartitionError& e) {
      try {
        nb::object cls = nb::module_::import_("mobman_pin.exceptions").attr("SingularPartitionError");
        nb::object exc = cls(e.what_block, e.coordinates, e.condition, e.hint);
        PyErr_SetObject(cls.ptr(), exc.ptr());
      } catch (nb::python_error& err) {
        err.restore();
      }
    } catch (const mobman::ControllerError& e) {
      try {
        nb::object cls = nb::module_::import_("mobman_pin.exceptions").attr("ControllerError");
        PyErr_SetString(cls.ptr(), e.what());
      } catch (nb::python_error& err) {
        err.restore();
      }
    } catch (const mobman::ActuationError& e) {
      try {
        nb::object cls = nb::module_::import_("mobman_pin.exceptions").attr("ActuationError");
        PyErr_SetString(cls.ptr(), e.what());
      } catch (nb::python_error& err) {
        err.restore();
      }
    } catch (const mobman::CurrentLoopError& e) {
      try {
        nb::object cls = nb::module_::import_("mobman_pin.exceptions").attr("CurrentLoopError");
        PyErr_SetString(cls.ptr(), e.what());
      } catch (nb::python_error& err) {
        err.restore();
      }
    } catch (const mobman::SingularKKTError& e) {
      try {
        nb::object cls = nb::module_::import_("numpy.linalg").attr("LinAlgError");
        PyErr_SetString(cls.ptr(), e.what());
      } catch (nb::python_error& err) {
        err.restore();
      }
    }
  });

  m.def(
      "set_step_profile",
      [](bool on) {
        mobman::step_profile().clear();
        mobman::step_profile().on = on;
      },
      "on"_a,
      "Switch the closed loop's step profile on or off (src/mobman/profile.hpp), its sums "
      "cleared; process-wide.");
  m.def(
      "step_profile",
      []() {
        nb::dict d;
        const mobman::StepProfile& p = mobman::step_profile();
        for (int i = 0; i < mobman::kProfParts; ++i) d[mobman::prof_part_name(i)] = p.sec[i];
        d["steps"] = p.steps;
        return d;
      },
      "Seconds spent in each part of ClosedLoop.advance since set_step_profile(True) (exclusive "
      "times: rest, dynamics, kkt, terms, law, electrics, log, contact, sensors) and the steps "
      "advanced.");

  m.def("model_roundtrip",
        [](const std::string& text) { return mobman::model_to_string(mobman::model_from_string(text)); },
        "text"_a,
        "Load a model serialized by pinocchio.Model.saveToString() and serialize it again (a test "
        "that C++ reads the model Python built).");

  nb::class_<mobman::PlaneContactSpec>(m, "PlaneContact",
                                       "A point of a frame on a plane: h = normal . p - offset [m].")
      .def("__init__",
           [](mobman::PlaneContactSpec* self, unsigned long frame_id, const Eigen::Vector3d& point,
              const Eigen::Vector3d& normal, double offset) {
             new (self) mobman::PlaneContactSpec();
             self->frame_id = frame_id;
             self->point = point;
             self->normal = normal;
             self->offset = offset;
           },
           "frame_id"_a, "point"_a, "normal"_a, "offset"_a)
      .def_ro("frame_id", &mobman::PlaneContactSpec::frame_id)
      .def_ro("point", &mobman::PlaneContactSpec::point)
      .def_ro("normal", &mobman::PlaneContactSpec::normal)
      .def_ro("offset", &mobman::PlaneContactSpec::offset);

  nb::class_<ConstrainedModel>(
      m, "ConstrainedModel",
      "C++ mirror of mobman_pin.model.projections.ConstrainedModel (partition null space). Build it "
      "with mobman_pin.sim._engine.compiled_model(model).")
      .def(
          "__init__",
          [](ConstrainedModel* self, const std::string& model, std::array<unsigned long, 2> wheel_joint_ids,
             double wheel_radius, std::array<int, 3> wheel_rows, int theta_index,
             std::vector<mobman::PlaneContactSpec> contacts, std::vector<int> independent,
             std::vector<int> wheel_dependent, std::vector<int> dependent, std::vector<int> motion,
             const MatrixXd& B, double max_condition, std::vector<std::string> wheel_dependent_names,
             std::vector<std::string> dependent_names) {
            mobman::ModelSpec spec;
            spec.wheel_joint_ids = {wheel_joint_ids[0], wheel_joint_ids[1]};
            spec.wheel_radius = wheel_radius;
            spec.wheel_rows = wheel_rows;
            spec.theta_index = theta_index;
            spec.contacts = std::move(contacts);
            spec.independent = std::move(independent);
            spec.wheel_dependent = std::move(wheel_dependent);
            spec.dependent = std::move(dependent);
            spec.motion = std::move(motion);
            spec.B = B;
            spec.max_condition = max_condition;
            spec.wheel_dependent_names = std::move(wheel_dependent_names);
            spec.dependent_names = std::move(dependent_names);
            new (self) ConstrainedModel(mobman::model_from_string(model), spec);
          },
          nb::kw_only(), "model"_a, "wheel_joint_ids"_a, "wheel_radius"_a, "wheel_rows"_a,
          "theta_index"_a, "contacts"_a, "independent"_a, "wheel_dependent"_a, "dependent"_a,
          "motion"_a, "B"_a, "max_condition"_a = 1e6,
          "wheel_dependent_names"_a = std::vector<std::string>(),
          "dependent_names"_a = std::vector<std::string>())
      .def_prop_ro("n", &ConstrainedModel::n, "nv")
      .def_prop_ro("l", &ConstrainedModel::l, "number of wheel constraints (3)")
      .def_prop_ro("k", &ConstrainedModel::k, "number of contacts")
      .def_prop_ro("p", &ConstrainedModel::p, "n - l")
      .def_prop_ro("m", &ConstrainedModel::m, "number of actuators")
      .def(
          "evaluate_tuple",
          [](ConstrainedModel& self, const VecIn& q, const VecIn& v) {
            const mobman::Terms& t = self.evaluate(q, v);
            return nb::make_tuple(
                copy(t.q), copy(t.v), copy(t.M), copy(t.C), copy(t.G), copy(t.A), copy(t.Adot),
                copy(t.h), copy(t.J), copy(t.Jdot), copy(t.H), copy(t.Hdot), copy(t.J1),
                copy(t.J1dot), copy(t.L), copy(t.Ldot), copy(t.M1), copy(t.C1), copy(t.G1),
                copy(t.B1), copy(t.Cbar), copy(t.Z), copy(t.eta_dot), copy(t.zeta_dot),
                copy(t.M_L), copy(t.C_L), copy(t.G_L));
          },
          "q"_a, "v"_a,
          "evaluate's terms as a tuple in ModelTerms' field order, then M_L, C_L, G_L (copies).")
      .def(
          "evaluate_into",
          [](ConstrainedModel& self, const In1& q_in, const In1& v_in, const In1& out) {
            const auto q = as_vec(q_in);
            const auto v = as_vec(v_in);
            if (!q.allFinite() || !v.allFinite())
              throw std::invalid_argument("evaluate: q and v must be finite");
            const mobman::Terms& t = self.evaluate(q, v);
            pack_into(out, "evaluate_into", t.q, t.v, t.M, t.C, t.G, t.A, t.Adot, t.h, t.J,
                      t.Jdot, t.H, t.Hdot, t.J1, t.J1dot, t.L, t.Ldot, t.M1, t.C1, t.G1, t.B1,
                      t.Cbar, t.Z, t.eta_dot, t.zeta_dot, t.M_L, t.C_L, t.G_L);
          },
          "q"_a.noconvert(), "v"_a.noconvert(), "out"_a.noconvert(),
          "evaluate's terms written into out (float64, C-contiguous; it may be read-only: the "
          "caller hands a buffer nothing else holds): ModelTerms' fields in order, then M_L, "
          "C_L, G_L, each row-major (TypeError for q, v that are not C-contiguous float64 "
          "arrays, ValueError for a wrong size or a non-finite entry).")
      .def(
          "set_dynamic_parameters", &ConstrainedModel::set_dynamic_parameters, "params"_a,
          "armature"_a,
          "Replace the bodies' inertias (params (10, njoints - 1): Pinocchio's dynamic "
          "parameters of each joint's body, Inertia.toDynamicParameters()) and the armature "
          "(nv); the next evaluate()/kkt() use them.")
      .def(
          "evaluate",
          [](ConstrainedModel& self, const VecIn& q, const VecIn& v) {
            return terms_dict(self.evaluate(q, v));
          },
          "q"_a, "v"_a,
          "All terms at (q [m, rad], v [m/s, rad/s]) as a dict of arrays (copies): q, v, M, C, G, "
          "A, Adot, h, J, Jdot, H, Hdot, J1, J1dot, L, Ldot, M1, C1, G1, B1, Cbar, Z, eta_dot, "
          "zeta_dot, M_L, C_L, G_L.")
      .def(
          "kkt",
          [](ConstrainedModel& self, const VecIn& q, const VecIn& v, const VecIn& tau,
             std::optional<VectorXd> disturbance, double baumgarte) {
            const auto& s = self.kkt(q, v, tau, disturbance ? &*disturbance : nullptr, baumgarte);
            nb::dict d;
            d["qdd"] = copy(s.qdd);
            d["lambda_n"] = copy(s.lambda_n);
            d["lambda_h"] = copy(s.lambda_h);
            d["A"] = copy(s.A);
            d["h"] = copy(s.h);
            d["J"] = copy(s.J);
            d["nle"] = copy(s.nle);
            d["Adv"] = copy(s.Adv);
            d["Jdv"] = copy(s.Jdv);
            return d;
          },
          "q"_a, "v"_a, "tau"_a, "disturbance"_a = nb::none(), "baumgarte"_a = 0.0,
          "KKT forward dynamics with Baumgarte gain [1/s]: dict qdd (n) [m/s^2, rad/s^2], "
          "lambda_n (3) [N], lambda_h (k) [N], and the step's A, h, J, nle = C v + G (n) "
          "[N, N m], Adv = Adot v (3) [m/s^2], Jdv = Jdot v (k) [m/s^2]. tau (m) [N m or N]; "
          "disturbance (n) [N, N m] on the left-hand side. Keeps the factorization for project "
          "and acceleration_change.")
      .def(
          "project",
          [](ConstrainedModel& self, const VecIn& v) {
            VectorXd out(self.n());
            self.project(v, out);
            return out;
          },
          "v"_a,
          "M-weighted projection of v (n) [m/s, rad/s] onto {A v = 0, J v = 0} at the last kkt "
          "state, with its factorization.")
      .def(
          "acceleration_change",
          [](ConstrainedModel& self, const VecIn& dtau) {
            VectorXd out(self.n());
            self.acceleration_change(dtau, out);
            return out;
          },
          "dtau"_a,
          "Change of qdd (n) when the actuator torques change by dtau (m) [N m or N] at the last "
          "kkt state; for currents dtau = G_r K_N dI.")
      .def("contact_position", &ConstrainedModel::contact_position, "i"_a = 0,
           "World position [m] of contact i's point at the last evaluate/kkt state.")
      .def("time_calls", &time_calls, "kind"_a, "q"_a, "v"_a, "tau"_a, "baumgarte"_a = 20.0,
           "count"_a = 1000,
           "Seconds per call of kind (evaluate, kkt, kkt_project, kkt_step, pinocchio_evaluate, "
           "pinocchio_kkt), looped count times in C++ (benchmarks).");

  nb::class_<PyClosedLoop>(
      m, "ClosedLoop",
      "The whole closed loop in C++ (mobman::ClosedLoop, the mirror of simulation.simulate); "
      "built by mobman_pin.sim.compiled.")
      .def(
          "__init__",
          [](PyClosedLoop* self, nb::object plant, nb::object nominal, bool shared,
             nb::dict motors, std::vector<int> motor_v_index, nb::dict controller,
             nb::dict settings, std::string label) {
            new (self) PyClosedLoop();
            ConstrainedModel& p = nb::cast<ConstrainedModel&>(plant);
            ConstrainedModel& q = nb::cast<ConstrainedModel&>(nominal);
            mobman::MotorSet ms;
            ms.L_a = vec_item(motors, "L_a");
            ms.R_a = vec_item(motors, "R_a");
            ms.K_e = vec_item(motors, "K_e");
            ms.K_N = vec_item(motors, "K_N");
            ms.G_r = vec_item(motors, "G_r");
            if (motors.contains("v_max") && !motors["v_max"].is_none())
              ms.v_max = vec_item(motors, "v_max");
            mobman::LoopSettings ls;
            ls.dt_sim = num_item(settings, "dt_sim");
            ls.control_every = nb::cast<int>(settings["control_every"]);
            ls.n_steps = nb::cast<long>(settings["n_steps"]);
            ls.log_every = nb::cast<int>(settings["log_every"]);
            ls.residual_bound = num_item(settings, "residual_bound");
            ls.baumgarte = num_item(settings, "baumgarte");
            ls.substeps = nb::cast<int>(settings["substeps"]);
            const std::string integ = nb::cast<std::string>(settings["integrator"]);
            if (integ == "heun") ls.integrator = mobman::Integrator::Heun;
            else if (integ == "euler") ls.integrator = mobman::Integrator::Euler;
            else if (integ == "ab2") ls.integrator = mobman::Integrator::AB2;
            else throw std::invalid_argument("integrator must be 'heun', 'euler' or 'ab2', got '" +
                                             integ + "'");
            self->loop = std::make_unique<mobman::ClosedLoop>(
                p, q, shared, ms, std::move(motor_v_index), controller_from(controller), ls,
                std::move(label));
            self->plant_ref = plant;
            self->nominal_ref = nominal;
            self->n = p.n();
            self->m = p.m();
            self->k = p.k();
            self->l = p.l();
            self->nz = p.p() - p.k();
            self->n_steps = ls.n_steps;
          },
          nb::kw_only(), "plant"_a, "nominal"_a, "shared"_a, "motors"_a, "motor_v_index"_a,
          "controller"_a, "settings"_a, "label"_a,
          "plant, nominal: _core.ConstrainedModel; shared: the nominal model equals the plant's "
          "(the controller reads the plant's Pinocchio results); motors: the true motors (L_a, "
          "R_a, K_e, K_N, G_r, v_max or None); motor_v_index: v index per motor; controller: "
          "motion, force, drive, schedule, gains, motors (nominal), motor_q_index, "
          "zeta_q_index; settings: dt_sim, control_every, n_steps, log_every, residual_bound, "
          "baumgarte, substeps, integrator; label: the controller's name in messages.")
      .def(
          "set_tables",
          [](PyClosedLoop& self, Table zeta, Table zeta_dot, Table zeta_ddot, Table lambda_d,
             std::vector<int> dist_index, std::optional<Table> dist,
             std::optional<Table> dist_next) {
            mobman::Tables t;
            const size_t rows = zeta.ndim() ? zeta.shape(0) : 0;
            t.n_ref = static_cast<long>(rows);
            t.zeta = table_ptr(zeta, rows, self.nz, "zeta");
            t.zeta_dot = table_ptr(zeta_dot, rows, self.nz, "zeta_dot");
            t.zeta_ddot = table_ptr(zeta_ddot, rows, self.nz, "zeta_ddot");
            t.lambda_d = table_ptr(lambda_d, rows, self.k, "lambda_d");
            t.dist_index = dist_index;
            if (!dist_index.empty()) {
              if (!dist || !dist_next)
                throw std::invalid_argument("dist and dist_next are needed with dist_index");
              t.dist = table_ptr(*dist, self.n_steps + 1, dist_index.size(), "dist");
              t.dist_next = table_ptr(*dist_next, self.n_steps + 1, dist_index.size(), "dist_next");
            }
            self.loop->set_tables(t);
            nb::list keep;
            keep.append(nb::cast(zeta)); keep.append(nb::cast(zeta_dot));
            keep.append(nb::cast(zeta_ddot)); keep.append(nb::cast(lambda_d));
            if (dist) keep.append(nb::cast(*dist));
            if (dist_next) keep.append(nb::cast(*dist_next));
            self.keep = keep;
          },
          "zeta"_a, "zeta_dot"_a, "zeta_ddot"_a, "lambda_d"_a, "dist_index"_a = std::vector<int>(),
          "dist"_a = nb::none(), "dist_next"_a = nb::none(),
          "The reference at the control instants (rows j = 0.., each (p - k) or (k,)), and the "
          "disturbance columns added into the coordinates dist_index at t_k = k dt_sim (dist) "
          "and t_k + dt_sim (dist_next), k = 0..n_steps.")
      .def(
          "set_logs",
          [](PyClosedLoop& self, nb::dict logs, size_t n_log) {
            mobman::LogBuffers b;
            b.n_log = static_cast<long>(n_log);
            const size_t n = self.n, m = self.m, k = self.k, nz = self.nz, l = self.l;
            b.t = out_ptr<OutF>(logs, "t", n_log, 1);
            b.q = out_ptr<OutF>(logs, "q", n_log, n);
            b.v = out_ptr<OutF>(logs, "v", n_log, n);
            b.I = out_ptr<OutF>(logs, "I", n_log, m);
            b.voltage = out_ptr<OutF>(logs, "voltage", n_log, m);
            b.I_ref = out_ptr<OutF>(logs, "I_ref", n_log, m);
            b.tau = out_ptr<OutF>(logs, "tau", n_log, m);
            b.lambda_h = out_ptr<OutF>(logs, "lambda_h", n_log, k);
            b.lambda_d = out_ptr<OutF>(logs, "lambda_d", n_log, k);
            b.zeta = out_ptr<OutF>(logs, "zeta", n_log, nz);
            b.zeta_d = out_ptr<OutF>(logs, "zeta_d", n_log, nz);
            b.zeta_dot_d = out_ptr<OutF>(logs, "zeta_dot_d", n_log, nz);
            b.h = out_ptr<OutF>(logs, "h", n_log, k);
            b.Av = out_ptr<OutF>(logs, "Av", n_log, l);
            b.Jv = out_ptr<OutF>(logs, "Jv", n_log, k);
            b.contact_point = out_ptr<OutF>(logs, "contact_point", n_log, 3);
            b.saturated = out_ptr<OutB>(logs, "saturated", n_log, 1);
            b.e_zeta = out_ptr<OutF>(logs, "diag_e_zeta", n_log, nz, true);
            b.e_lambda = out_ptr<OutF>(logs, "diag_e_lambda", n_log, k, true);
            b.u_a = out_ptr<OutF>(logs, "diag_u_a", n_log, nz, true);
            b.u_b = out_ptr<OutF>(logs, "diag_u_b", n_log, k, true);
            b.r = out_ptr<OutF>(logs, "diag_r", n_log, nz, true);
            b.I_d = out_ptr<OutF>(logs, "diag_I_d", n_log, m, true);
            b.delta = out_ptr<OutF>(logs, "diag_delta", n_log, 1, true);
            b.in_contact = out_ptr<OutB>(logs, "in_contact", n_log, 1, true);
            b.friction_force = out_ptr<OutF>(logs, "friction_force", n_log, 3, true);
            b.friction_power = out_ptr<OutF>(logs, "friction_power", n_log, 1, true);
            b.q_meas = out_ptr<OutF>(logs, "q_meas", n_log, n, true);
            b.v_meas = out_ptr<OutF>(logs, "v_meas", n_log, n, true);
            b.I_meas = out_ptr<OutF>(logs, "I_meas", n_log, m, true);
            b.lambda_meas = out_ptr<OutF>(logs, "lambda_meas", n_log, k, true);
            self.loop->set_logs(b);
            self.keep.append(logs);
          },
          "logs"_a, "n_log"_a,
          "The log arrays (simulate()'s names and shapes, C-contiguous, n_log rows; diag_* "
          "optional), written in place by advance().")
      .def(
          "start",
          [](PyClosedLoop& self, const VecIn& q0, const VecIn& v0, const VecIn& I0) {
            self.loop->start(q0, v0, I0);
          },
          "q0"_a, "v0"_a, "I0"_a, "The initial state; resets the controller.")
      .def(
          "advance",
          [](PyClosedLoop& self, long k_end) {
            nb::gil_scoped_release release;
            return self.loop->advance(k_end);
          },
          "k_end"_a,
          "Run the steps up to k_end (exclusive), the end of the run or a fault, without the GIL; "
          "returns the next step.")
      .def_prop_ro("done", [](PyClosedLoop& self) { return self.loop->done(); })
      .def_prop_ro("step", [](PyClosedLoop& self) { return self.loop->step(); },
                   "the next step, or the last one after the run")
      .def_prop_ro("time", [](PyClosedLoop& self) { return self.loop->time(); })
      .def_prop_ro("log_rows", [](PyClosedLoop& self) { return self.loop->log_rows(); })
      .def_prop_ro("saturated_steps", [](PyClosedLoop& self) { return self.loop->saturated_steps(); })
      .def_prop_ro("loop_name", [](PyClosedLoop& self) { return std::string(self.loop->loop_name()); })
      .def_prop_ro("has_r", [](PyClosedLoop& self) { return self.loop->controller().diag.has_r; })
      .def_prop_ro(
          "fault",
          [](PyClosedLoop& self) -> nb::object {
            const auto& f = self.loop->fault();
            if (!f.set) return nb::none();
            return nb::make_tuple(f.time, f.signal, f.value,
                                  f.has_bound ? nb::cast(f.bound) : nb::none());
          },
          "None, or (time [s], signal, value, bound or None) of the failing sample")
      .def(
          "state",
          [](PyClosedLoop& self) {
            return nb::make_tuple(copy(self.loop->q()), copy(self.loop->v()), copy(self.loop->I()));
          },
          "(q, v, I) now (copies)")
      .def(
          "set_contact",
          [](PyClosedLoop& self, bool unilateral, double mu, double viscous, double v_eps) {
            mobman::ContactParams p;
            p.unilateral = unilateral;
            p.mu = mu;
            p.viscous = viscous;
            p.v_eps = v_eps;
            self.loop->set_contact(p);
          },
          nb::kw_only(), "unilateral"_a, "mu"_a, "viscous"_a, "v_eps"_a,
          "The contact model (plant/contact.py): unilateral contact, Coulomb mu [-], viscous "
          "[N s/m], v_eps [m/s]; before start().")
      .def(
          "set_sensors",
          [](PyClosedLoop& self, nb::dict spec, std::optional<Table> enc, std::optional<Table> vel,
             std::optional<Table> force, std::optional<Table> cur, long n_rows,
             std::optional<Table> pose) {
            mobman::SensorSpec s;
            s.dt_control = num_item(spec, "dt_control");
            s.encoders = nb::cast<bool>(spec["encoders"]);
            if (s.encoders) {
              s.enc_std = vec_item(spec, "enc_std");
              s.enc_step = vec_item(spec, "enc_step");
              s.enc_noise = nb::cast<bool>(spec["enc_noise"]);
              s.enc_quant = nb::cast<bool>(spec["enc_quant"]);
              s.enc_delay = nb::cast<int>(spec["enc_delay"]);
            }
            s.velocity = nb::cast<bool>(spec["velocity"]);
            if (s.velocity) {
              s.vel_differentiated = nb::cast<bool>(spec["vel_differentiated"]);
              s.vel_std = num_item(spec, "vel_std");
              s.vel_beta = num_item(spec, "vel_beta");
              s.vel_delay = nb::cast<int>(spec["vel_delay"]);
            }
            s.force = nb::cast<bool>(spec["force"]);
            if (s.force) {
              s.f_std = num_item(spec, "f_std");
              s.f_bias = num_item(spec, "f_bias");
              s.f_beta = num_item(spec, "f_beta");
              s.f_sat = num_item(spec, "f_sat");
              s.f_delay = nb::cast<int>(spec["f_delay"]);
            }
            s.current = nb::cast<bool>(spec["current"]);
            if (s.current) {
              s.c_std = num_item(spec, "c_std");
              s.c_res = num_item(spec, "c_res");
              s.c_delay = nb::cast<int>(spec["c_delay"]);
            }
            // the base pose: "truth" (absent), "odometry" or "external"
            const std::string src =
                spec.contains("pose") ? nb::cast<std::string>(spec["pose"]) : "truth";
            if (src == "odometry" || src == "external") {
              s.pose = src == "odometry" ? 1 : 2;
              const auto base = nb::cast<std::vector<long>>(spec["pose_base"]);
              if (base.size() != 3) throw std::invalid_argument("set_sensors: pose_base is (x, y, theta)");
              s.ix = base[0]; s.iy = base[1]; s.ith = base[2];
              if (s.pose == 1) {
                const auto wheels = nb::cast<std::vector<long>>(spec["pose_wheels"]);
                const auto M = nb::cast<std::vector<double>>(spec["pose_odometry"]);
                if (wheels.size() != 2 || M.size() != 6)
                  throw std::invalid_argument(
                      "set_sensors: pose_wheels is (left, right), pose_odometry the (3, 2) map "
                      "row-major");
                s.iwl = wheels[0]; s.iwr = wheels[1];
                for (int i = 0; i < 6; ++i) s.odo[i] = M[static_cast<size_t>(i)];
              } else {
                s.pose_std_xy = num_item(spec, "pose_std_xy");
                s.pose_std_th = num_item(spec, "pose_std_theta");
              }
            } else if (src != "truth") {
              throw std::invalid_argument("set_sensors: pose is 'truth', 'odometry' or 'external', got '" + src + "'");
            }
            mobman::SensorNoise z;
            z.n_rows = n_rows;
            const size_t rows = static_cast<size_t>(n_rows);
            if (enc) z.enc = table_ptr(*enc, rows, self.n, "enc");
            if (vel) z.vel = table_ptr(*vel, rows, self.n, "vel");
            if (force) z.force = table_ptr(*force, rows, self.k, "force");
            if (cur) z.cur = table_ptr(*cur, rows, self.m, "cur");
            if (pose) z.pose = table_ptr(*pose, rows, 3, "pose");
            if (s.pose == 2 && (s.pose_std_xy > 0 || s.pose_std_th > 0) && !z.pose)
              throw std::invalid_argument("set_sensors: the pose noise table is missing (one row "
                                          "of 3 per control instant)");
            self.loop->set_sensors(s, z);
            for (auto* t : {&enc, &vel, &force, &cur, &pose})
              if (*t) self.keep.append(nb::cast(**t));
          },
          "spec"_a, "enc"_a = nb::none(), "vel"_a = nb::none(), "force"_a = nb::none(),
          "cur"_a = nb::none(), "n_rows"_a = 0, "pose"_a = nb::none(),
          "The sensor models (plant/sensors.py; spec: the channels' parameters, the base pose's "
          "source 'truth' | 'odometry' | 'external' with pose_base, pose_wheels, pose_odometry, "
          "pose_std_xy [m], pose_std_theta [rad]) and their noise tables (one row per control "
          "instant, standard normal, drawn in Python); before start().")
      .def_prop_ro(
          "contact_events",
          [](PyClosedLoop& self) {
            nb::list out;
            const auto* c = self.loop->contact();
            if (!c) return out;
            for (const auto& e : c->events()) out.append(contact_event_dict(e));
            return out;
          },
          "The contact model's events (plant/contact.py's dicts), in time order")
      .def(
          "set_external",
          [](PyClosedLoop& self, bool on) { self.loop->set_external(on); }, "on"_a,
          "External controller mode: advance() returns at every control instant with waiting "
          "== 1 until set_command / set_external_loop (see mobman::ClosedLoop).")
      .def_prop_ro("waiting", [](PyClosedLoop& self) { return static_cast<int>(self.loop->waiting()); },
                   "0: not waiting; 1: for a command (set_command, set_external_loop); 2: for "
                   "the step's electrics (set_electrics, fail_electrics)")
      .def(
          "measurement",
          [](PyClosedLoop& self) {
            const auto& L = *self.loop;
            return nb::make_tuple(copy(L.meas_q()), copy(L.meas_v()), copy(L.meas_I()),
                                  copy(L.meas_lambda()), copy(L.I()));
          },
          "(q, v, I, lambda_h, I_true) at the present control instant (copies): what the "
          "controller measures (the sensor models' output, else the truth), and the true "
          "currents")
      .def(
          "measurement_into",
          [](PyClosedLoop& self, const In1& out) {
            const auto& L = *self.loop;
            pack_into(out, "measurement_into", L.meas_q(), L.meas_v(), L.meas_I(),
                      L.meas_lambda(), L.I());
          },
          "out"_a.noconvert(),
          "measurement()'s five vectors written one after another into out (2 n + 2 m + k "
          "float64 values: q, v, I, lambda_h, I_true).")
      .def(
          "set_command",
          [](PyClosedLoop& self, const std::string& kind, const In1& v_ff, const In1& I_ref,
             const In1& K, const In1& K_i, const In1& z, const In1& mu, double delta,
             const std::string& name) {
            mobman::LoopKind k;
            if (kind == "voltage") k = mobman::LoopKind::Voltage;
            else if (kind == "pi") k = mobman::LoopKind::PI;
            else if (kind == "robust") k = mobman::LoopKind::Robust;
            else throw std::invalid_argument("set_command: kind must be voltage, pi or robust");
            return self.loop->set_command(k, as_vec(v_ff), as_vec(I_ref), as_vec(K), as_vec(K_i),
                                          as_vec(z), as_vec(mu), delta, name);
          },
          "kind"_a, "v_ff"_a, "I_ref"_a, "K"_a, "K_i"_a, "z"_a, "mu"_a, "delta"_a, "name"_a,
          "The shipped current loop for the coming control period (m-vectors or one value; mu: "
          "r <= 3 robust bounds [V], delta [A V]); name: its class name. Returns whether its "
          "voltages at the present currents are finite (if not, nothing is set).")
      .def(
          "set_voltage_command",
          [](PyClosedLoop& self, const In1& v_ff, const std::string& name) {
            static const VectorXd empty;
            return self.loop->set_command(mobman::LoopKind::Voltage, as_vec(v_ff), empty, empty,
                                          empty, empty, empty, 1.0, name);
          },
          "v_ff"_a, "name"_a,
          "set_command for a VoltageOutput (v_ff: m values, or one) [V]: its two arguments "
          "only.")
      .def(
          "set_external_loop",
          [](PyClosedLoop& self, const VecIn& I_ref, const std::string& name) {
            self.loop->set_external_loop(I_ref, name);
          },
          "I_ref"_a, "name"_a,
          "The caller's own current loop for the coming period (I_ref (m) [A] for the log, NaN: "
          "none): advance() then waits for every step's electrics.")
      .def(
          "set_electrics",
          [](PyClosedLoop& self, const VecIn& I_new, const VecIn& I_mean, const VecIn& v_mean,
             bool sat, const VecIn& v_peak, const VecIn& I_peak, const VecIn& energy) {
            self.loop->set_electrics(I_new, I_mean, v_mean, sat, v_peak, I_peak, energy);
          },
          "I_new"_a, "I_mean"_a, "v_mean"_a, "saturated"_a, "v_peak"_a, "I_peak"_a, "energy"_a,
          "The step's electrics (Plant.electrical_advance): currents at its end, mean current, "
          "mean applied voltage, saturated, |v|, |I| peaks over its substeps, and its energies "
          "(ElectricalStep.energy flattened row-major: 4 m values [J], added into the ledger).")
      .def(
          "instant_into",
          [](PyClosedLoop& self, const In1& out) {
            const auto& L = *self.loop;
            if (!L.step_ready())
              throw std::logic_error("instant_into: no plant step at this instant yet");
            pack_into(out, "instant_into", L.step_lambda_h(), L.step_h(), L.step_Av(),
                      L.step_Jv());
          },
          "out"_a.noconvert(),
          "The present step's true contact force lambda_h (k) [N] and residuals h (k) [m], "
          "A v (l), J v (k) [m/s] written one after another into out (3 k + l float64).")
      .def_prop_ro(
          "period_voltage",
          [](PyClosedLoop& self) {
            const auto& L = *self.loop;
            return nb::make_tuple(copy(L.period_voltage_sum()), L.period_steps());
          },
          "(sum of the steps' mean applied voltages (m) [V], number of steps) since the last "
          "command")
      .def_prop_ro("in_contact", [](PyClosedLoop& self) { return self.loop->step_in_contact(); },
                   "whether the tool touches at the present step (the contact model)")
      .def(
          "observe_into",
          [](PyClosedLoop& self, const In1& out) {
            const auto& L = *self.loop;
            if (!L.step_ready()) throw std::logic_error("observe_into: no plant step yet");
            const Index m = self.m;
            const size_t head = static_cast<size_t>(2 * self.n + 3 * m + 2 * self.k);
            if (out.shape(0) != head + 7)
              throw std::invalid_argument("observe_into: out must have 2 n + 3 m + 2 k + 7 values");
            pack_into(out, "observe_into", L.meas_q(), L.meas_v(), L.meas_I(),
                      L.meas_lambda(), L.I(), L.step_lambda_h(), L.period_voltage_sum(),
                      Eigen::Matrix<double, 7, 1>::Zero().eval());
            double* p = const_cast<double*>(out.data());
            const long np_ = L.period_steps();
            if (np_ > 1)
              for (Index i = 0; i < m; ++i) p[2 * self.n + 2 * m + 2 * self.k + i] /= static_cast<double>(np_);
            const bool c = L.step_in_contact();
            auto amax = [](const VectorXd& x) { return x.size() ? x.cwiseAbs().maxCoeff() : 0.0; };
            double* t = p + head;
            t[0] = c ? amax(L.step_h()) : 0.0;
            t[1] = amax(L.step_Av());
            t[2] = c ? amax(L.step_Jv()) : 0.0;
            t[3] = L.step_lambda_h().size() ? L.step_lambda_h().minCoeff() : 0.0;
            t[4] = c ? 1.0 : 0.0;
            t[5] = static_cast<double>(L.saturated_steps());
            t[6] = L.time();
          },
          "out"_a.noconvert(),
          "One stepped instant (mobman_pin/sim/stepping.py) into out (2 n + 3 m + 2 k + 7 "
          "float64): the measurement q, v, I, lambda_h, the true I and lambda_h, the mean "
          "applied voltage since the last command (m) [V], then max |h| [m], max |A v|, "
          "max |J v| [m/s] (h, J v 0 for a separated tool), min lambda_h [N], in contact (1/0), "
          "saturated steps so far, t [s].")
      .def("use_controller", [](PyClosedLoop& self) { self.loop->use_controller(); },
           "External mode, waiting for a command: the compiled controller's update for this "
           "control instant instead (ControllerError for non-finite voltages).")
      .def(
          "set_state",
          [](PyClosedLoop& self, const VecIn& q, const VecIn& v, const VecIn& I) {
            self.loop->set_state(q, v, I);
          },
          "q"_a, "v"_a, "I"_a,
          "External mode, waiting for a command: replace q, v (n) [m, rad, m/s, rad/s] and I "
          "(m) [A]; the next advance() takes this step again from its start and waits here.")
      .def(
          "fail_electrics", [](PyClosedLoop& self, const std::string& msg) { self.loop->fail_electrics(msg); },
          "message"_a, "The step's current loop failed (CurrentLoopError): a divergence.")
      .def_prop_ro(
          "loop_state",
          [](PyClosedLoop& self) {
            const auto& L = self.loop->active_loop();
            return nb::make_tuple(copy(L.z), L.s_prev);
          },
          "(z (m) [A s], s_prev [A] or -1) of the active current loop: the PI integral and the "
          "robust solve's warm start")
      .def_prop_ro(
          "figures",
          [](PyClosedLoop& self) {
            const auto& f = self.loop->figures();
            nb::dict d;
            d["v_peak"] = copy(f.v_peak); d["v_peak_t"] = copy(f.v_peak_t);
            d["I_peak"] = copy(f.I_peak); d["I_peak_t"] = copy(f.I_peak_t);
            d["vs_peak"] = copy(f.vs_peak); d["vs_peak_t"] = copy(f.vs_peak_t);
            d["Is_peak"] = copy(f.Is_peak); d["Is_peak_t"] = copy(f.Is_peak_t);
            d["h_max"] = f.h_max; d["Av_max"] = f.Av_max; d["Jv_max"] = f.Jv_max;
            d["h_max_t"] = f.h_max_t; d["Av_max_t"] = f.Av_max_t; d["Jv_max_t"] = f.Jv_max_t;
            return d;
          },
          "The running figures over every step: v_peak, I_peak (m) [V], [A] and their times "
          "[s]; h_max [m], Av_max, Jv_max [m/s] and their times")
      .def_prop_ro(
          "energy",
          [](PyClosedLoop& self) {
            const auto& e = self.loop->energy();
            nb::dict d;
            d["input"] = copy(e.input); d["resistive"] = copy(e.resistive);
            d["magnetic"] = copy(e.magnetic); d["back_emf"] = copy(e.back_emf);
            d["motor_work"] = e.motor_work; d["disturbance_work"] = e.disturbance_work;
            d["friction_work"] = e.friction_work;
            return d;
          },
          "The per-motor energy ledger over every electrical substep (m each) [J]: input "
          "int v I dt, resistive int R_a I^2 dt, magnetic 1/2 L_a dI^2, back_emf int K_e w I dt; "
          "and the mechanics' work over every step [J]: motor_work, disturbance_work, "
          "friction_work")
      .def(
          "pinocchio_floor",
          [](PyClosedLoop& self, long count) {
            nb::gil_scoped_release release;
            return self.loop->pinocchio_floor(count);
          },
          "count"_a = 1000,
          "Seconds per step of only the Pinocchio calls a step makes, at the present state.");
}
