// Python module toolkit._bridge: strings in, serialized casadi Functions out.
// No CasADi or Pinocchio object crosses the boundary (docs/design.md, section
// "The CasADi-Pinocchio bridge").
#include <nanobind/nanobind.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include <tuple>

#include "bridge.hpp"

namespace nb = nanobind;
namespace pb = pinocchio_bridge;

using ConstraintTuple = std::tuple<int, std::vector<double>, int, std::vector<double>>;

NB_MODULE(_bridge, m)
{
  m.doc() = "Pinocchio algorithms instantiated with casadi::SX (serialized casadi.Function).";
  m.def("rnea", &pb::rnea, nb::arg("model"));
  m.def("crba", &pb::crba, nb::arg("model"));
  m.def("aba", &pb::aba, nb::arg("model"));
  m.def("gravity", &pb::gravity, nb::arg("model"));
  m.def("nle", &pb::nle, nb::arg("model"));
  m.def("coriolis", &pb::coriolis, nb::arg("model"));
  m.def("aba_derivatives", &pb::aba_derivatives, nb::arg("model"));
  m.def("rnea_derivatives", &pb::rnea_derivatives, nb::arg("model"));
  m.def("integrate", &pb::integrate, nb::arg("model"));
  m.def("difference", &pb::difference, nb::arg("model"));
  m.def("center_of_mass", &pb::center_of_mass, nb::arg("model"));
  m.def("frame_placement", &pb::frame_placement, nb::arg("model"), nb::arg("frame_id"),
        nb::arg("name"));
  m.def("frame_jacobian", &pb::frame_jacobian, nb::arg("model"), nb::arg("frame_id"),
        nb::arg("reference_frame"), nb::arg("name"));
  m.def(
    "constraint_dynamics",
    [](const std::string & model, const std::vector<ConstraintTuple> & constraints, double kp,
       double kd) {
      std::vector<pb::PointConstraint> cs;
      for (const auto & c : constraints)
        cs.push_back({std::get<0>(c), std::get<1>(c), std::get<2>(c), std::get<3>(c)});
      nb::gil_scoped_release release;
      return pb::constraint_dynamics(model, cs, kp, kd);
    },
    nb::arg("model"), nb::arg("constraints"), nb::arg("baumgarte_kp") = 0.0,
    nb::arg("baumgarte_kd") = 0.0);
}
