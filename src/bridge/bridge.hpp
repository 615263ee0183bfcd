// Pinocchio's templated algorithms instantiated with casadi::SX, returned as
// serialized casadi::Function objects (docs/design.md, section "The CasADi-Pinocchio bridge").
#pragma once

#include <string>
#include <vector>

#include <casadi/casadi.hpp>

namespace pinocchio_bridge
{

  /// One 3-D point loop-closure constraint between two joints.
  /// Placements are 12 numbers: rotation (row-major 3x3) then translation.
  struct PointConstraint
  {
    int joint1;
    std::vector<double> placement1;
    int joint2;
    std::vector<double> placement2;
  };

  // Each function takes the model as serialized by pinocchio's saveToString()
  // and returns casadi::Function::serialize() of the generated function.
  std::string rnea(const std::string & model);
  std::string crba(const std::string & model);
  std::string aba(const std::string & model);
  std::string gravity(const std::string & model);
  std::string nle(const std::string & model);
  std::string coriolis(const std::string & model);
  // Analytic derivatives: (q, v, tau) -> (a, da/dq, da/dv, da/dtau = M^-1) and
  // (q, v, a) -> (tau, dtau/dq, dtau/dv, dtau/da = M).
  std::string aba_derivatives(const std::string & model);
  std::string rnea_derivatives(const std::string & model);

  std::string integrate(const std::string & model);
  std::string difference(const std::string & model);
  std::string center_of_mass(const std::string & model);
  std::string frame_placement(const std::string & model, int frame_id, const std::string & name);
  std::string frame_jacobian(
    const std::string & model, int frame_id, int reference_frame, const std::string & name);
  std::string constraint_dynamics(
    const std::string & model,
    const std::vector<PointConstraint> & constraints,
    double baumgarte_kp,
    double baumgarte_kd);

} // namespace pinocchio_bridge
