// The nanobind bindings of mobman::ContactStepper (src/mobman/contact.hpp) for testing
// (tests/test_compiled_contact.py): _core.ContactStepper, built from a _core.ConstrainedModel.
// bindings.cpp's NB_MODULE calls bind_contact(m).
#include <chrono>
#include <optional>
#include <string>

#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/string.h>

#include "mobman/constrained_model.hpp"
#include "mobman/contact.hpp"

namespace nb = nanobind;
using namespace nb::literals;
using mobman::ConstrainedModel;
using mobman::ContactStepper;
using mobman::VectorXd;

namespace {

using VecIn = Eigen::Ref<const VectorXd>;

template <typename T>
nb::object copy(const T& x) {
  return nb::cast(x, nb::rv_policy::copy);
}

nb::dict step_dict(const mobman::ContactStep& s) {
  nb::dict d;
  d["q"] = copy(s.q);
  d["v"] = copy(s.v);
  d["qdd"] = copy(s.qdd);
  d["lambda_n"] = copy(s.lambda_n);
  d["lambda_h"] = copy(s.lambda_h);
  d["h"] = copy(s.h);
  d["Av"] = copy(s.Av);
  d["Jv"] = copy(s.Jv);
  d["in_contact"] = s.in_contact;
  d["friction_force"] = copy(VectorXd(s.friction_force));
  d["friction_power"] = s.friction_power;
  d["contact_point"] = copy(VectorXd(s.contact_point));
  d["switched"] = s.switched;
  return d;
}

}  // namespace

// the Python stepper's event dicts (plant/contact.py), the same keys
nb::dict contact_event_dict(const mobman::ContactEvent& e) {
  nb::dict d;
  d["t"] = e.t;
  if (e.kind == mobman::ContactEvent::kImpact) {
    d["kind"] = "impact";
    d["gap_m"] = e.gap_m;
    d["Jv_before_m_s"] = e.Jv_before_m_s;
    d["Jv_after_m_s"] = e.Jv_after_m_s;
    d["dv_norm"] = e.dv_norm;
    d["kinetic_energy_loss_J"] = e.kinetic_energy_loss_J;
  } else {
    d["kind"] = "separation";
    d["gap_m"] = e.gap_m;
    d["lambda_h_N"] = e.lambda_h_N;
  }
  return d;
}

void bind_contact(nb::module_& m) {
  nb::register_exception_translator([](const std::exception_ptr& p, void*) {
    try {
      std::rethrow_exception(p);
    } catch (const mobman::ContactProblemError& e) {
      try {
        nb::object cls = nb::module_::import_("mobman_pin.exceptions").attr("ContactProblemError");
        nb::object exc = cls(e.mu, e.den);
        PyErr_SetObject(cls.ptr(), exc.ptr());
      } catch (nb::python_error& err) {
        err.restore();
      }
    }
  });

  // the contact model's needs in ConstrainedModel, for the tests (tests/test_compiled_contact.py)
  m.def(
      "model_kkt_free",
      [](ConstrainedModel& self, const VecIn& q, const VecIn& v, const VecIn& tau,
         std::optional<VectorXd> disturbance, double baumgarte, bool project) {
        const VectorXd* d = disturbance ? &*disturbance : nullptr;
        const auto& s = project ? self.kkt_free_projected(q, v, tau, d, baumgarte)
                                : self.kkt_free(q, v, tau, d, baumgarte);
        nb::dict out;
        out["q"] = copy(s.q);
        out["v"] = copy(s.v);
        out["qdd"] = copy(s.qdd);
        out["lambda_n"] = copy(s.lambda_n);
        out["lambda_h"] = copy(s.lambda_h);
        out["h"] = copy(s.h);
        out["Av"] = copy(s.Av);
        out["Jv"] = copy(s.Jv);
        out["contact"] = s.contact;
        return out;
      },
      "model"_a, "q"_a, "v"_a, "tau"_a, "disturbance"_a = nb::none(), "baumgarte"_a = 0.0,
      "project"_a = false,
      "ConstrainedModel::kkt_free / kkt_free_projected (the wheels only): dict q, v, qdd, "
      "lambda_n, lambda_h (0), h, Av, Jv, contact (False); keeps the factorization.");
  m.def(
      "model_kkt_solve",
      [](ConstrainedModel& self, const mobman::MatrixXd& rhs) {
        mobman::MatrixXd out(rhs.rows(), rhs.cols());
        self.kkt_solve(rhs, out);
        return out;
      },
      "model"_a, "rhs"_a,
      "ConstrainedModel::kkt_solve: the last factorized KKT system solved for rhs (N, c).");
  m.def(
      "model_kkt_size", [](ConstrainedModel& self) { return self.kkt_size(); }, "model"_a,
      "Rows of the last factorization (n + l + k, or n + l after kkt_free).");
  m.def(
      "model_contact_jacobian",
      [](ConstrainedModel& self, Eigen::Index i) {
        mobman::MatrixXd Jc(3, self.n());
        Eigen::Matrix3d R;
        self.contact_jacobian(i, Jc, R);
        return nb::make_tuple(copy(Jc), copy(mobman::MatrixXd(R)));
      },
      "model"_a, "i"_a = 0,
      "ConstrainedModel::contact_jacobian: (Jc (3, n), R (3, 3)) at the last state.");
  m.def(
      "model_mass_matrix",
      [](ConstrainedModel& self, const VecIn& q) { return copy(self.mass_matrix(q)); }, "model"_a,
      "q"_a, "ConstrainedModel::mass_matrix: M(q) (n, n).");
  m.def(
      "model_project",
      [](ConstrainedModel& self, const VecIn& v) {
        VectorXd out(self.n());
        self.project(v, out);
        return out;
      },
      "model"_a, "v"_a, "ConstrainedModel::project with the last factorization.");

  nb::class_<ContactStepper>(
      m, "ContactStepper",
      "C++ mirror of mobman_pin.plant.contact.ContactStepper (unilateral contact, contact "
      "friction) on a _core.ConstrainedModel with one plane contact. It runs the model's kkt "
      "functions: use the plant's model, not the nominal one.")
      .def(
          "__init__",
          [](ContactStepper* self, ConstrainedModel& model, bool unilateral, double mu,
             double viscous, double v_eps) {
            mobman::ContactParams p;
            p.unilateral = unilateral;
            p.mu = mu;
            p.viscous = viscous;
            p.v_eps = v_eps;
            new (self) ContactStepper(model, p);
          },
          "model"_a, nb::kw_only(), "unilateral"_a = false, "mu"_a = 0.0, "viscous"_a = 0.0,
          "v_eps"_a = 1e-3, nb::keep_alive<1, 2>(),
          "model: the plant's _core.ConstrainedModel (kept alive); unilateral: the surface cannot "
          "pull; mu [-], viscous [N s/m], v_eps [m/s]: [contact.friction].")
      .def(
          "step",
          [](ContactStepper& self, const VecIn& q, const VecIn& v, const VecIn& tau,
             std::optional<VectorXd> disturbance, double baumgarte, double t, bool project) {
            return step_dict(
                self.step(q, v, tau, disturbance ? &*disturbance : nullptr, baumgarte, t, project));
          },
          "q"_a, "v"_a, "tau"_a, "disturbance"_a = nb::none(), "baumgarte"_a = 0.0, "t"_a = 0.0,
          "project"_a = true,
          "ContactStepper.step with tau = G_r K_N I [N m or N], disturbance d(t) (n) [N, N m] or "
          "None, baumgarte [1/s], t [s]: dict q, v, qdd, lambda_n, lambda_h, h, Av, Jv, "
          "in_contact, friction_force (3) [N], friction_power [W], contact_point (3) [m], "
          "switched (copies).")
      .def(
          "predict",
          [](ContactStepper& self, const VecIn& q, const VecIn& v, const VecIn& tau,
             std::optional<VectorXd> disturbance, double baumgarte, double t, bool project) {
            return step_dict(self.predict(q, v, tau, disturbance ? &*disturbance : nullptr,
                                          baumgarte, t, project));
          },
          "q"_a, "v"_a, "tau"_a, "disturbance"_a = nb::none(), "baumgarte"_a = 0.0, "t"_a = 0.0,
          "project"_a = false,
          "ContactStepper.predict: the plant at a predictor state, no switching (as step).")
      .def(
          "acceleration_change",
          [](ContactStepper& self, const VecIn& dtau) {
            VectorXd out(self.model().n());
            self.acceleration_change(dtau, out);
            return out;
          },
          "dtau"_a,
          "Change of qdd (n) [m/s^2, rad/s^2] for a torque change dtau (m) [N m or N] at the last "
          "step/predict, exact with friction.")
      .def_prop_ro(
          "events",
          [](ContactStepper& self) {
            nb::list out;
            for (const auto& e : self.events()) out.append(contact_event_dict(e));
            return out;
          },
          "The contact events as plant/contact.py's dicts (copies).")
      .def_prop_rw("in_contact", &ContactStepper::in_contact, &ContactStepper::set_in_contact)
      .def_prop_ro("switched", &ContactStepper::switched)
      .def_prop_ro(
          "last_impact",
          [](ContactStepper& self) -> nb::object {
            if (!self.has_impact()) return nb::none();
            return nb::make_tuple(copy(self.impact_v_minus()), copy(self.impact_v_plus()));
          },
          "(v-, v+) of the latest impact [m/s, rad/s], or None")
      .def("reset", &ContactStepper::reset, "In contact, no events (a new run).")
      .def(
          "time_calls",
          [](ContactStepper& self, const std::string& kind, const VecIn& q, const VecIn& v,
             const VecIn& tau, std::optional<VectorXd> disturbance, double baumgarte, double t,
             long count) {
            if (count < 1) throw std::invalid_argument("count must be >= 1");
            if (kind != "step" && kind != "predict" && kind != "impact")
              throw std::invalid_argument("kind must be step, predict or impact, got '" + kind +
                                          "'");
            const VectorXd* d = disturbance ? &*disturbance : nullptr;
            VectorXd out = VectorXd::Zero(self.model().n());
            const VectorXd dtau = VectorXd::Constant(self.model().m(), 0.1);
            const bool step = kind == "step", impact = kind == "impact";
            nb::gil_scoped_release release;
            const auto t0 = std::chrono::steady_clock::now();
            for (long i = 0; i < count; ++i) {
              if (impact) {  // every call from the separated state, the events cleared
                self.reset();
                self.set_in_contact(false);
              }
              if (step || impact) self.step(q, v, tau, d, baumgarte, t, true);
              else self.predict(q, v, tau, d, baumgarte, t, false);
              self.acceleration_change(dtau, out);
            }
            const auto t1 = std::chrono::steady_clock::now();
            return std::chrono::duration<double>(t1 - t0).count() / static_cast<double>(count);
          },
          "kind"_a, "q"_a, "v"_a, "tau"_a, "disturbance"_a = nb::none(), "baumgarte"_a = 0.0,
          "t"_a = 0.0, "count"_a = 1000,
          "Seconds per call of step (project=True) or predict (project=False), each followed by "
          "acceleration_change, looped count times in C++ at the same arguments (benchmarks; "
          "the malloc-count test). A step that switches changes the stepper's state; impact: "
          "reset(), in_contact = False, then step (a gap closing every call).");
}
