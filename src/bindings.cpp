// mobman_pin._core: nanobind bindings of the compiled engine (src/mobman/). Import it through
// mobman_pin._engine, which checks the pin version first.
#include <chrono>
#include <optional>
#include <string>
#include <vector>

#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>
#include <nanobind/stl/array.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <pinocchio/config.hpp>

#include "mobman/constrained_model.hpp"
#include "mobman/model_io.hpp"

namespace nb = nanobind;
using namespace nb::literals;
using mobman::ConstrainedModel;
using mobman::MatrixXd;
using mobman::VectorXd;

namespace {

using VecIn = Eigen::Ref<const VectorXd>;

template <typename T>
nb::object copy(const T& x) {
  return nb::cast(x, nb::rv_policy::copy);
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

}  // namespace

NB_MODULE(_core, m) {
  m.doc() = "mobman-pin's compiled engine (C++ on Pinocchio's library); use mobman_pin._engine.";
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
    } catch (const mobman::SingularKKTError& e) {
      try {
        nb::object cls = nb::module_::import_("numpy.linalg").attr("LinAlgError");
        PyErr_SetString(cls.ptr(), e.what());
      } catch (nb::python_error& err) {
        err.restore();
      }
    }
  });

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
      "C++ mirror of mobman_pin.projections.ConstrainedModel (partition null space). Build it "
      "with mobman_pin._engine.compiled_model(model).")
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
            return d;
          },
          "q"_a, "v"_a, "tau"_a, "disturbance"_a = nb::none(), "baumgarte"_a = 0.0,
          "KKT forward dynamics with Baumgarte gain [1/s]: dict qdd (n) [m/s^2, rad/s^2], "
          "lambda_n (3) [N], lambda_h (k) [N], and the step's A, h, J. tau (m) [N m or N]; "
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
}
