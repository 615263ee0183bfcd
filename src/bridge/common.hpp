// Shared helpers for the two translation units of the bridge (internal).
#pragma once

#include <string>

#include "pinocchio/autodiff/casadi.hpp"
#include "pinocchio/multibody.hpp"

namespace pinocchio_bridge
{
  using SX = ::casadi::SX;
  using ModelSX = pinocchio::ModelTpl<SX>;
  using DataSX = pinocchio::DataTpl<SX>;
  using VectorSX = Eigen::Matrix<SX, Eigen::Dynamic, 1>;
  using MatrixSX = Eigen::Matrix<SX, Eigen::Dynamic, Eigen::Dynamic>;

  /// Rebuild the double model from its serialized form and cast it to SX.
  ModelSX load_model_sx(const std::string & serialized);

  /// A symbolic column and its Eigen view.
  struct SymVector
  {
    SX sym;
    VectorSX eig;
    SymVector(const std::string & name, long n)
    : sym(SX::sym(name, n))
    , eig(n)
    {
      for (long i = 0; i < n; ++i)
        eig[i] = sym(i);
    }
  };

  template<typename Derived>
  SX to_sx(const Eigen::MatrixBase<Derived> & m)
  {
    SX out(m.rows(), m.cols());
    for (Eigen::Index i = 0; i < m.rows(); ++i)
      for (Eigen::Index j = 0; j < m.cols(); ++j)
        out(i, j) = m(i, j);
    return out;
  }
} // namespace pinocchio_bridge
