// Translation unit 2: configuration space, frames, centre of mass and
// constraint dynamics.
#include "common.hpp"
#include "bridge.hpp"

#include <stdexcept>

#include "pinocchio/algorithm/joint-configuration.hpp"
#include "pinocchio/algorithm/kinematics.hpp"
#include "pinocchio/algorithm/frames.hpp"
#include "pinocchio/algorithm/jacobian.hpp"
#include "pinocchio/algorithm/center-of-mass.hpp"
#include "pinocchio/algorithm/constrained-dynamics.hpp"

namespace pinocchio_bridge
{
  std::string integrate(const std::string & model_str)
  {
    ModelSX model = load_model_sx(model_str);
    SymVector q("q", model.nq), v("v", model.nv);
    VectorSX out(model.nq);
    pinocchio::integrate(model, q.eig, v.eig, out);
    ::casadi::Function f("integrate", {q.sym, v.sym}, {to_sx(out)}, {"q", "v"}, {"q_next"});
    return f.serialize();
  }

  std::string difference(const std::string & model_str)
  {
    ModelSX model = load_model_sx(model_str);
    SymVector q0("q0", model.nq), q1("q1", model.nq);
    VectorSX out(model.nv);
    pinocchio::difference(model, q0.eig, q1.eig, out);
    ::casadi::Function f("difference", {q0.sym, q1.sym}, {to_sx(out)}, {"q0", "q1"}, {"v"});
    return f.serialize();
  }

  std::string center_of_mass(const std::string & model_str)
  {
    ModelSX model = load_model_sx(model_str);
    DataSX data(model);
    SymVector q("q", model.nq);
    pinocchio::centerOfMass(model, data, q.eig);
    ::casadi::Function f("center_of_mass", {q.sym}, {to_sx(data.com[0])}, {"q"}, {"com"});
    return f.serialize();
  }

  static void check_frame(const ModelSX & model, int frame_id)
  {
    if (frame_id < 0 || frame_id >= static_cast<int>(model.nframes))
      throw std::out_of_range("frame index " + std::to_string(frame_id) + " out of range");
  }

  std::string frame_placement(const std::string & model_str, int frame_id, const std::string & name)
  {
    ModelSX model = load_model_sx(model_str);
    check_frame(model, frame_id);
    DataSX data(model);
    SymVector q("q", model.nq);
    pinocchio::forwardKinematics(model, data, q.eig);
    const auto & oMf = pinocchio::updateFramePlacement(model, data, frame_id);
    ::casadi::Function f(
      name, {q.sym}, {to_sx(oMf.translation()), to_sx(oMf.rotation())}, {"q"},
      {"translation", "rotation"});
    return f.serialize();
  }

  std::string frame_jacobian(
    const std::string & model_str, int frame_id, int reference_frame, const std::string & name)
  {
    ModelSX model = load_model_sx(model_str);
    check_frame(model, frame_id);
    if (reference_frame < 0 || reference_frame > 2)
      throw std::invalid_argument("reference_frame must be 0 (WORLD), 1 (LOCAL) or 2 (LOCAL_WORLD_ALIGNED)");
    DataSX data(model);
    SymVector q("q", model.nq);
    MatrixSX J = MatrixSX::Zero(6, model.nv);
    pinocchio::computeFrameJacobian(
      model, data, q.eig, frame_id, static_cast<pinocchio::ReferenceFrame>(reference_frame), J);
    ::casadi::Function f(name, {q.sym}, {to_sx(J)}, {"q"}, {"J"});
    return f.serialize();
  }

  static pinocchio::SE3Tpl<SX> placement_from(const std::vector<double> & p)
  {
    if (p.size() != 12)
      throw std::invalid_argument("a placement needs 12 numbers (rotation row-major, translation)");
    pinocchio::SE3Tpl<SX>::Matrix3 R;
    pinocchio::SE3Tpl<SX>::Vector3 t;
    for (int i = 0; i < 3; ++i)
    {
      for (int j = 0; j < 3; ++j)
        R(i, j) = p[3 * i + j];
      t[i] = p[9 + i];
    }
    return pinocchio::SE3Tpl<SX>(R, t);
  }

  std::string constraint_dynamics(
    const std::string & model_str,
    const std::vector<PointConstraint> & constraints,
    double baumgarte_kp,
    double baumgarte_kd)
  {
    using ConstraintModel = pinocchio::RigidConstraintModelTpl<SX>;
    using ConstraintData = pinocchio::RigidConstraintDataTpl<SX>;
    ModelSX model = load_model_sx(model_str);
    DataSX data(model);
    std::vector<ConstraintModel, Eigen::aligned_allocator<ConstraintModel>> cmodels;
    std::vector<ConstraintData, Eigen::aligned_allocator<ConstraintData>> cdatas;
    for (const auto & c : constraints)
    {
      if (c.joint1 < 0 || c.joint1 >= model.njoints || c.joint2 < 0 || c.joint2 >= model.njoints)
        throw std::out_of_range("constraint joint index out of range");
      ConstraintModel cm(
        pinocchio::CONTACT_3D, model, static_cast<pinocchio::JointIndex>(c.joint1),
        placement_from(c.placement1), static_cast<pinocchio::JointIndex>(c.joint2),
        placement_from(c.placement2), pinocchio::LOCAL);
      cm.baumgarte_corrector_parameters().Kp = baumgarte_kp;
      cm.baumgarte_corrector_parameters().Kd = baumgarte_kd;
      cmodels.push_back(cm);
    }
    for (const auto & cm : cmodels)
      cdatas.push_back(ConstraintData(cm));
    pinocchio::initConstraintDynamics(model, data, cmodels, cdatas);
    SymVector q("q", model.nq), v("v", model.nv), tau("tau", model.nv);
    pinocchio::ProximalSettingsTpl<SX> settings(1e-12, 0., 1);
    pinocchio::constraintDynamics(model, data, q.eig, v.eig, tau.eig, cmodels, cdatas, settings);
    ::casadi::Function f(
      "constraint_dynamics", {q.sym, v.sym, tau.sym}, {to_sx(data.ddq), to_sx(data.lambda_c)},
      {"q", "v", "tau"}, {"a", "lambda"});
    return f.serialize();
  }
} // namespace pinocchio_bridge
