// Translation unit 1: model hand-off and the dynamics algorithms.
#include "common.hpp"
#include "bridge.hpp"

#include "pinocchio/serialization.hpp"
#include "pinocchio/algorithm/rnea.hpp"
#include "pinocchio/algorithm/crba.hpp"
#include "pinocchio/algorithm/aba.hpp"

namespace pinocchio_bridge
{
  ModelSX load_model_sx(const std::string & serialized)
  {
    pinocchio::Model model;
    model.loadFromString(serialized);
    return model.cast<SX>();
  }

  std::string rnea(const std::string & model_str)
  {
    ModelSX model = load_model_sx(model_str);
    DataSX data(model);
    SymVector q("q", model.nq), v("v", model.nv), a("a", model.nv);
    pinocchio::rnea(model, data, q.eig, v.eig, a.eig);
    ::casadi::Function f(
      "rnea", {q.sym, v.sym, a.sym}, {to_sx(data.tau)}, {"q", "v", "a"}, {"tau"});
    return f.serialize();
  }

  std::string crba(const std::string & model_str)
  {
    ModelSX model = load_model_sx(model_str);
    DataSX data(model);
    SymVector q("q", model.nq);
    pinocchio::crba(model, data, q.eig);
    // Pinocchio fills only the upper triangle.
    data.M.template triangularView<Eigen::StrictlyLower>() =
      data.M.transpose().template triangularView<Eigen::StrictlyLower>();
    ::casadi::Function f("crba", {q.sym}, {to_sx(data.M)}, {"q"}, {"M"});
    return f.serialize();
  }

  std::string aba(const std::string & model_str)
  {
    ModelSX model = load_model_sx(model_str);
    DataSX data(model);
    SymVector q("q", model.nq), v("v", model.nv), tau("tau", model.nv);
    pinocchio::aba(model, data, q.eig, v.eig, tau.eig);
    ::casadi::Function f(
      "aba", {q.sym, v.sym, tau.sym}, {to_sx(data.ddq)}, {"q", "v", "tau"}, {"a"});
    return f.serialize();
  }

  std::string gravity(const std::string & model_str)
  {
    ModelSX model = load_model_sx(model_str);
    DataSX data(model);
    SymVector q("q", model.nq);
    pinocchio::computeGeneralizedGravity(model, data, q.eig);
    ::casadi::Function f("gravity", {q.sym}, {to_sx(data.g)}, {"q"}, {"g"});
    return f.serialize();
  }

  std::string nle(const std::string & model_str)
  {
    ModelSX model = load_model_sx(model_str);
    DataSX data(model);
    SymVector q("q", model.nq), v("v", model.nv);
    pinocchio::nonLinearEffects(model, data, q.eig, v.eig);
    ::casadi::Function f("nle", {q.sym, v.sym}, {to_sx(data.nle)}, {"q", "v"}, {"h"});
    return f.serialize();
  }

  std::string coriolis(const std::string & model_str)
  {
    ModelSX model = load_model_sx(model_str);
    DataSX data(model);
    SymVector q("q", model.nq), v("v", model.nv);
    pinocchio::computeCoriolisMatrix(model, data, q.eig, v.eig);
    ::casadi::Function f("coriolis", {q.sym, v.sym}, {to_sx(data.C)}, {"q", "v"}, {"C"});
    return f.serialize();
  }
} // namespace pinocchio_bridge
