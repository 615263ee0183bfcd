// Translation unit 3: Pinocchio's analytic derivatives of the dynamics (Carpentier and
// Mansard, RSS 2018), instantiated on casadi::SX. Their graphs are several times smaller
// than CasADi's automatic differentiation through ABA or RNEA: the C that a robot's
// dynamics Jacobian is compiled from shrinks accordingly.
#include "common.hpp"
#include "bridge.hpp"

#include "pinocchio/algorithm/aba-derivatives.hpp"
#include "pinocchio/algorithm/rnea-derivatives.hpp"

namespace pinocchio_bridge
{
  namespace
  {
    /// (q, v, w) -> (value, d/dq, d/dv, d/dw) of one of Pinocchio's derivative algorithms:
    /// run(model, data, q, v, w, d_dq, d_dv, d_dw) fills the three nv x nv derivatives; the
    /// last (M or M^-1) may come back with its upper triangle only and is symmetrised.
    template<typename Run, typename Value>
    std::string derivative_function(
      const std::string & model_str, const std::string & name, const std::vector<std::string> & names,
      Run run, Value value)
    {
      ModelSX model = load_model_sx(model_str);
      DataSX data(model);
      SymVector q("q", model.nq), v("v", model.nv), w(names[2], model.nv);
      MatrixSX d_dq = MatrixSX::Zero(model.nv, model.nv);
      MatrixSX d_dv = MatrixSX::Zero(model.nv, model.nv);
      MatrixSX d_dw = MatrixSX::Zero(model.nv, model.nv);
      run(model, data, q.eig, v.eig, w.eig, d_dq, d_dv, d_dw);
      d_dw.template triangularView<Eigen::StrictlyLower>() =
        d_dw.transpose().template triangularView<Eigen::StrictlyLower>();
      ::casadi::Function f(
        name, {q.sym, v.sym, w.sym}, {to_sx(value(data)), to_sx(d_dq), to_sx(d_dv), to_sx(d_dw)},
        {"q", "v", names[2]}, {names[3], names[4], names[5], names[6]});
      return f.serialize();
    }
  } // namespace

  std::string aba_derivatives(const std::string & model_str)
  {
    return derivative_function(
      model_str, "aba_derivatives", {"q", "v", "tau", "a", "da_dq", "da_dv", "da_dtau"},
      [](auto &... args) { pinocchio::computeABADerivatives(args...); },
      [](const DataSX & data) -> const VectorSX & { return data.ddq; });
  }

  std::string rnea_derivatives(const std::string & model_str)
  {
    return derivative_function(
      model_str, "rnea_derivatives", {"q", "v", "a", "tau", "dtau_dq", "dtau_dv", "dtau_da"},
      [](auto &... args) { pinocchio::computeRNEADerivatives(args...); },
      [](const DataSX & data) -> const VectorSX & { return data.tau; });
  }
} // namespace pinocchio_bridge
