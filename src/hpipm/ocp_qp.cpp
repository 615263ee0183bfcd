// Python module mpc.rti._hpipm: HPIPM's Riccati-based interior-point solver of the
// optimal-control QP, linked against the libhpipm/libblasfeo that the casadi wheel ships.
//
//   min  sum_k ½ [u_k; x_k]' [R_k S_k; S_k' Q_k] [u_k; x_k] + r_k' u_k + q_k' x_k   (+ slack costs)
//   s.t. x_{k+1} = A_k x_k + B_k u_k + b_k,                        k = 0..N-1
//        lbx_k <= x_k[idxbx_k] <= ubx_k,  lbu_k <= u_k[idxbu_k] <= ubu_k,
//        lg_k <= C_k x_k + D_k u_k <= ug_k,                        k = 0..N (no u_N)
//
// with the same nx at every node and nu on nodes 0..N-1. Dimensions are fixed at
// construction and all memory (QP, solution, arguments, workspace) is allocated there:
// a solve allocates nothing. Every setter writes one field for all stages from one
// NumPy array (any strides: views of stacked stage outputs need no copy); every getter
// writes one field for all stages into a preallocated C-contiguous array. Infinite
// bounds are masked out (HPIPM's d_mask), so ±inf is a valid bound.
//
// Ragged fields (the stages' boxes, general rows and slacks differ in size) are the
// concatenation over the stages: lbx is (sum_k nbx_k,), C is (sum_k ng_k, nx), D is
// (sum_{k<N} ng_k, nu), Zl is (sum_k ns_k,).
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <stdexcept>
#include <string>
#include <tuple>
#include <unordered_map>
#include <vector>

extern "C" {
#include <blasfeo_d_aux.h>
#include <hpipm_d_ocp_qp.h>
#include <hpipm_d_ocp_qp_dim.h>
#include <hpipm_d_ocp_qp_ipm.h>
#include <hpipm_d_ocp_qp_sol.h>
}

namespace nb = nanobind;

namespace {

using InArray = nb::ndarray<const double, nb::device::cpu>;
using OutArray = nb::ndarray<double, nb::c_contig, nb::device::cpu>;

// A 64-byte aligned, zeroed block owned by the solver (HPIPM/BLASFEO want cache-line alignment).
class Block {
 public:
  Block() = default;
  Block(const Block &) = delete;
  Block & operator=(const Block &) = delete;
  ~Block() { std::free(ptr_); }
  void * reset(size_t bytes) {
    std::free(ptr_);
    size_t size = (bytes + 63) / 64 * 64 + 64;
    ptr_ = std::aligned_alloc(64, size);
    if (ptr_ == nullptr) throw std::bad_alloc();
    std::memset(ptr_, 0, size);
    return ptr_;
  }

 private:
  void * ptr_ = nullptr;
};

enum hpipm_mode mode_from_name(const std::string & name) {
  if (name == "speed_abs") return SPEED_ABS;
  if (name == "speed") return SPEED;
  if (name == "balance") return BALANCE;
  if (name == "robust") return ROBUST;
  throw std::invalid_argument("unknown HPIPM mode '" + name + "': choose speed_abs, speed, balance or robust");
}

std::string shape_text(const InArray & a) {
  std::string s = "(";
  for (size_t i = 0; i < a.ndim(); ++i) s += (i ? ", " : "") + std::to_string(a.shape(i));
  return s + (a.ndim() == 1 ? ",)" : ")");
}

std::string shape_text(const std::vector<size_t> & shape) {
  std::string s = "(";
  for (size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  return s + (shape.size() == 1 ? ",)" : ")");
}

}  // namespace

class OcpQp {
 public:
  OcpQp(int N, int nx, int nu, const std::vector<std::vector<int>> & idxbx,
        const std::vector<std::vector<int>> & idxbu, const std::vector<int> & ng,
        const std::vector<std::vector<int>> & idxs, const std::string & mode)
      : N_(N), nx_(nx), nu_(nu), idxbx_(idxbx), idxbu_(idxbu), ng_(ng), idxs_(idxs) {
    if (N < 1 || nx < 1 || nu < 1) throw std::invalid_argument("N, nx and nu must be >= 1");
    if ((int)idxbx.size() != N + 1) throw std::invalid_argument("idxbx needs N + 1 index lists");
    if ((int)idxbu.size() != N) throw std::invalid_argument("idxbu needs N index lists");
    if ((int)ng.size() != N + 1) throw std::invalid_argument("ng needs N + 1 row counts");
    if ((int)idxs.size() != N + 1) throw std::invalid_argument("idxs needs N + 1 index lists");
    nx_v_.assign(N + 1, nx);
    nu_v_.assign(N + 1, nu);
    nu_v_[N] = 0;
    for (int k = 0; k <= N; ++k) {
      nbx_v_.push_back((int)idxbx[k].size());
      nbu_v_.push_back(k < N ? (int)idxbu[k].size() : 0);
      ns_v_.push_back((int)idxs[k].size());
      if (ng[k] < 0) throw std::invalid_argument("ng[" + std::to_string(k) + "] < 0");
      check_indices("idxbx", k, idxbx[k], nx);
      if (k < N) check_indices("idxbu", k, idxbu[k], nu);
      check_indices("idxs", k, idxs[k], nbu_v_[k] + nbx_v_[k] + ng[k]);
    }
    off_bx_ = offsets(nbx_v_);
    off_bu_ = offsets(nbu_v_);
    off_g_ = offsets(ng_);
    off_s_ = offsets(ns_v_);
    off_c_.assign(N + 2, 0);
    for (int k = 0; k <= N; ++k) off_c_[k + 1] = off_c_[k] + 2 * (nbx_v_[k] + nbu_v_[k] + ng_[k] + ns_v_[k]);
    int max_rows = nx + nu;
    for (int k = 0; k <= N; ++k) max_rows = std::max(max_rows, std::max(ng_[k], nbx_v_[k] + nbu_v_[k]));
    tmp_.assign((size_t)max_rows * (nx + nu) + 1, 0.0);
    mask_.assign((size_t)max_rows + 1, 0.0);

    d_ocp_qp_dim_create(N, &dim_, dim_mem_.reset(d_ocp_qp_dim_memsize(N)));
    d_ocp_qp_dim_set_all(nx_v_.data(), nu_v_.data(), nbx_v_.data(), nbu_v_.data(), ng_.data(),
                         ns_v_.data(), &dim_);
    d_ocp_qp_create(&dim_, &qp_, qp_mem_.reset(d_ocp_qp_memsize(&dim_)));
    d_ocp_qp_set_all_zero(&qp_);
    for (int k = 0; k <= N; ++k) {
      if (nbx_v_[k]) d_ocp_qp_set_idxbx(k, idxbx_[k].data(), &qp_);
      if (k < N && nbu_v_[k]) d_ocp_qp_set_idxbu(k, idxbu_[k].data(), &qp_);
      if (ns_v_[k]) d_ocp_qp_set_idxs(k, idxs_[k].data(), &qp_);
    }
    d_ocp_qp_sol_create(&dim_, &sol_, sol_mem_.reset(d_ocp_qp_sol_memsize(&dim_)));
    d_ocp_qp_ipm_arg_create(&dim_, &arg_, arg_mem_.reset(d_ocp_qp_ipm_arg_memsize(&dim_)));
    set_mode(mode);
  }

  // -- arguments ---------------------------------------------------------------------
  // HPIPM's defaults of the mode (all other arguments are reset to them), then a new
  // workspace (it caches the mode's factorisation choices and the statistics' size).
  void set_mode(const std::string & mode) {
    enum hpipm_mode m = mode_from_name(mode);
    d_ocp_qp_ipm_arg_set_default(m, &arg_);
    mode_ = mode;
    iter_max_ = arg_.iter_max;
    rebuild_workspace();
  }

  void set_int_option(const std::string & name, int value) {
    using IntSetter = void (*)(int *, struct d_ocp_qp_ipm_arg *);
    static const std::unordered_map<std::string, IntSetter> plain = {
        {"pred_corr", d_ocp_qp_ipm_arg_set_pred_corr},
        {"cond_pred_corr", d_ocp_qp_ipm_arg_set_cond_pred_corr},
        {"split_step", d_ocp_qp_ipm_arg_set_split_step},
        {"t0_init", d_ocp_qp_ipm_arg_set_t0_init},
        {"comp_res_exit", d_ocp_qp_ipm_arg_set_comp_res_exit},
        {"comp_res_pred", d_ocp_qp_ipm_arg_set_comp_res_pred},
        {"comp_dual_sol_eq", d_ocp_qp_ipm_arg_set_comp_dual_sol_eq},
        {"update_fact_exit", d_ocp_qp_ipm_arg_set_update_fact_exit},
    };
    if (name == "iter_max") {
      if (value < 1) throw std::invalid_argument("iter_max must be >= 1");
      d_ocp_qp_ipm_arg_set_iter_max(&value, &arg_);
      iter_max_ = value;
      if (value > ws_stat_max_) rebuild_workspace();  // the statistics' rows (allocated here, not per solve)
    } else if (name == "warm_start") {
      if (value < 0 || value > 3) throw std::invalid_argument("warm_start must be 0, 1, 2 or 3");
      d_ocp_qp_ipm_arg_set_warm_start(&value, &arg_);
    } else if (name == "ric_alg") {
      if (value != 0 && value != 1) throw std::invalid_argument("ric_alg must be 0 (classic) or 1 (square-root)");
      d_ocp_qp_ipm_arg_set_ric_alg(&value, &arg_);
      rebuild_workspace();  // the workspace caches the Riccati variant
    } else {
      auto it = plain.find(name);
      if (it == plain.end()) throw std::invalid_argument("HPIPM has no integer option '" + name + "'");
      it->second(&value, &arg_);
    }
  }

  void set_float_option(const std::string & name, double value) {
    using FloatSetter = void (*)(double *, struct d_ocp_qp_ipm_arg *);
    static const std::unordered_map<std::string, FloatSetter> setters = {
        {"tol_stat", d_ocp_qp_ipm_arg_set_tol_stat},   {"tol_eq", d_ocp_qp_ipm_arg_set_tol_eq},
        {"tol_ineq", d_ocp_qp_ipm_arg_set_tol_ineq},   {"tol_comp", d_ocp_qp_ipm_arg_set_tol_comp},
        {"mu0", d_ocp_qp_ipm_arg_set_mu0},             {"alpha_min", d_ocp_qp_ipm_arg_set_alpha_min},
        {"reg_prim", d_ocp_qp_ipm_arg_set_reg_prim},   {"lam_min", d_ocp_qp_ipm_arg_set_lam_min},
        {"t_min", d_ocp_qp_ipm_arg_set_t_min},         {"tau_min", d_ocp_qp_ipm_arg_set_tau_min},
        {"lam0_min", d_ocp_qp_ipm_arg_set_lam0_min},   {"t0_min", d_ocp_qp_ipm_arg_set_t0_min},
    };
    auto it = setters.find(name);
    if (it == setters.end()) throw std::invalid_argument("HPIPM has no floating-point option '" + name + "'");
    if (!std::isfinite(value)) throw std::invalid_argument("option '" + name + "' must be finite");
    it->second(&value, &arg_);
  }

  // -- QP data -------------------------------------------------------------------------
  void set(const std::string & field, const InArray & a) {
    const int N = N_, nx = nx_, nu = nu_;
    if (field == "A") return set_matrices(field, a, N, nx, nx, d_ocp_qp_set_A);
    if (field == "B") return set_matrices(field, a, N, nx, nu, d_ocp_qp_set_B);
    if (field == "Q") return set_matrices(field, a, N + 1, nx, nx, d_ocp_qp_set_Q);
    if (field == "S") return set_matrices(field, a, N, nu, nx, d_ocp_qp_set_S);
    if (field == "R") return set_matrices(field, a, N, nu, nu, d_ocp_qp_set_R);
    if (field == "b") return set_vectors(field, a, N, nx, d_ocp_qp_set_b);
    if (field == "q") return set_vectors(field, a, N + 1, nx, d_ocp_qp_set_q);
    if (field == "r") return set_vectors(field, a, N, nu, d_ocp_qp_set_r);
    if (field == "lbx") return set_bounds(field, a, nbx_v_, off_bx_, N + 1, d_ocp_qp_set_lbx, d_ocp_qp_set_lbx_mask);
    if (field == "ubx") return set_bounds(field, a, nbx_v_, off_bx_, N + 1, d_ocp_qp_set_ubx, d_ocp_qp_set_ubx_mask);
    if (field == "lbu") return set_bounds(field, a, nbu_v_, off_bu_, N, d_ocp_qp_set_lbu, d_ocp_qp_set_lbu_mask);
    if (field == "ubu") return set_bounds(field, a, nbu_v_, off_bu_, N, d_ocp_qp_set_ubu, d_ocp_qp_set_ubu_mask);
    if (field == "lg") return set_bounds(field, a, ng_, off_g_, N + 1, d_ocp_qp_set_lg, d_ocp_qp_set_lg_mask);
    if (field == "ug") return set_bounds(field, a, ng_, off_g_, N + 1, d_ocp_qp_set_ug, d_ocp_qp_set_ug_mask);
    if (field == "C") return set_row_blocks(field, a, N + 1, nx, d_ocp_qp_set_C);
    if (field == "D") return set_row_blocks(field, a, N, nu, d_ocp_qp_set_D);
    if (field == "Zl") return set_ragged(field, a, ns_v_, off_s_, d_ocp_qp_set_Zl);
    if (field == "Zu") return set_ragged(field, a, ns_v_, off_s_, d_ocp_qp_set_Zu);
    if (field == "zl") return set_ragged(field, a, ns_v_, off_s_, d_ocp_qp_set_zl);
    if (field == "zu") return set_ragged(field, a, ns_v_, off_s_, d_ocp_qp_set_zu);
    if (field == "lls") return set_ragged(field, a, ns_v_, off_s_, d_ocp_qp_set_lls);
    if (field == "lus") return set_ragged(field, a, ns_v_, off_s_, d_ocp_qp_set_lus);
    throw std::invalid_argument("unknown QP field '" + field + "'");
  }

  // -- solve ---------------------------------------------------------------------------
  std::tuple<int, int> solve() {
    {
      nb::gil_scoped_release release;
      d_ocp_qp_ipm_solve(&qp_, &sol_, &arg_, &ws_);
    }
    int status = 0, iter = 0;
    d_ocp_qp_ipm_get_status(&ws_, &status);
    d_ocp_qp_ipm_get_iter(&ws_, &iter);
    return {status, iter};
  }

  // Infinity norms of the last solve's residuals: stationarity, equalities, inequalities,
  // complementarity (HPIPM's, computed on exit in the relative formulation).
  std::tuple<double, double, double, double> residuals() {
    double r[4];
    d_ocp_qp_ipm_get_max_res_stat(&ws_, r);
    d_ocp_qp_ipm_get_max_res_eq(&ws_, r + 1);
    d_ocp_qp_ipm_get_max_res_ineq(&ws_, r + 2);
    d_ocp_qp_ipm_get_max_res_comp(&ws_, r + 3);
    return {r[0], r[1], r[2], r[3]};
  }

  // -- solution ------------------------------------------------------------------------
  void get(const std::string & field, OutArray out) { solution_field(field, out.data(), out.size(), true); }

  void set_solution(const std::string & field, OutArray value) {
    solution_field(field, value.data(), value.size(), false);
  }

  // -- dimensions ----------------------------------------------------------------------
  int N() const { return N_; }
  int nx() const { return nx_; }
  int nu() const { return nu_; }
  std::vector<int> nbx() const { return nbx_v_; }
  std::vector<int> nbu() const { return {nbu_v_.begin(), nbu_v_.end() - 1}; }
  std::vector<int> ng() const { return ng_; }
  std::vector<int> ns() const { return ns_v_; }
  std::string mode() const { return mode_; }
  int iter_max() const { return iter_max_; }
  // Entries of the stage-wise multiplier/slack vectors "lam" and "t" (HPIPM's order per
  // stage: [lb (nbu, nbx), lg, ub (nbu, nbx), ug, ls, us]).
  int n_constraints() const { return off_c_[N_ + 1]; }
  std::vector<int> constraint_offsets() const { return off_c_; }

 private:
  using MatSetter = void (*)(int, double *, struct d_ocp_qp *);
  using VecSetter = void (*)(int, double *, struct d_ocp_qp *);
  using SolGet = void (*)(int, struct d_ocp_qp_sol *, double *);
  using SolSet = void (*)(int, double *, struct d_ocp_qp_sol *);

  static void check_indices(const char * name, int k, const std::vector<int> & idx, int n) {
    for (size_t i = 0; i < idx.size(); ++i) {
      if (idx[i] < 0 || idx[i] >= n)
        throw std::invalid_argument(std::string(name) + "[" + std::to_string(k) + "] holds " +
                                    std::to_string(idx[i]) + ", outside 0.." + std::to_string(n - 1));
      for (size_t j = 0; j < i; ++j)
        if (idx[j] == idx[i])
          throw std::invalid_argument(std::string(name) + "[" + std::to_string(k) + "] repeats " +
                                      std::to_string(idx[i]));
    }
  }

  static std::vector<int> offsets(const std::vector<int> & sizes) {
    std::vector<int> off(sizes.size() + 1, 0);
    for (size_t k = 0; k < sizes.size(); ++k) off[k + 1] = off[k] + sizes[k];
    return off;
  }

  static void check_shape(const std::string & field, const InArray & a, const std::vector<size_t> & shape) {
    bool ok = a.ndim() == shape.size();
    for (size_t i = 0; ok && i < shape.size(); ++i) ok = (size_t)a.shape(i) == shape[i];
    if (!ok)
      throw std::invalid_argument("QP field '" + field + "' must have shape " + shape_text(shape) + ", got " +
                                  shape_text(a));
  }

  void rebuild_workspace() {
    d_ocp_qp_ipm_ws_create(&dim_, &arg_, &ws_, ws_mem_.reset(d_ocp_qp_ipm_ws_memsize(&dim_, &arg_)));
    ws_stat_max_ = arg_.stat_max;
  }

  // (stages, rows, cols) stacked matrices, written column-major into HPIPM's setter.
  void set_matrices(const std::string & field, const InArray & a, int stages, int rows, int cols,
                    MatSetter setter) {
    check_shape(field, a, {(size_t)stages, (size_t)rows, (size_t)cols});
    const double * p = a.data();
    const int64_t s0 = a.stride(0), s1 = a.stride(1), s2 = a.stride(2);
    double * t = tmp_.data();
    for (int k = 0; k < stages; ++k) {
      const double * pk = p + k * s0;
      for (int j = 0; j < cols; ++j)
        for (int i = 0; i < rows; ++i) t[i + j * rows] = pk[i * s1 + j * s2];
      setter(k, t, &qp_);
    }
  }

  void set_vectors(const std::string & field, const InArray & a, int stages, int n, VecSetter setter) {
    check_shape(field, a, {(size_t)stages, (size_t)n});
    const double * p = a.data();
    const int64_t s0 = a.stride(0), s1 = a.stride(1);
    double * t = tmp_.data();
    for (int k = 0; k < stages; ++k) {
      for (int i = 0; i < n; ++i) t[i] = p[k * s0 + i * s1];
      setter(k, t, &qp_);
    }
  }

  // Concatenated per-stage vectors.
  void set_ragged(const std::string & field, const InArray & a, const std::vector<int> & sizes,
                  const std::vector<int> & off, VecSetter setter) {
    check_shape(field, a, {(size_t)off.back()});
    const double * p = a.data();
    const int64_t s0 = a.stride(0);
    double * t = tmp_.data();
    for (size_t k = 0; k < sizes.size(); ++k) {
      if (!sizes[k]) continue;
      for (int i = 0; i < sizes[k]; ++i) t[i] = p[(off[k] + i) * s0];
      setter((int)k, t, &qp_);
    }
  }

  // Concatenated per-stage bounds; a non-finite entry is masked out (no constraint).
  void set_bounds(const std::string & field, const InArray & a, const std::vector<int> & sizes,
                  const std::vector<int> & off, int stages, VecSetter setter, VecSetter mask_setter) {
    check_shape(field, a, {(size_t)off[stages]});
    const double * p = a.data();
    const int64_t s0 = a.stride(0);
    double * t = tmp_.data();
    double * m = mask_.data();
    for (int k = 0; k < stages; ++k) {
      if (!sizes[k]) continue;
      for (int i = 0; i < sizes[k]; ++i) {
        double v = p[(off[k] + i) * s0];
        bool finite = std::isfinite(v);
        t[i] = finite ? v : 0.0;
        m[i] = finite ? 1.0 : 0.0;
      }
      setter(k, t, &qp_);
      mask_setter(k, m, &qp_);
    }
  }

  // Row blocks of the general constraints, stacked over `stages` stages: (sum ng_k, cols).
  void set_row_blocks(const std::string & field, const InArray & a, int stages, int cols, MatSetter setter) {
    check_shape(field, a, {(size_t)off_g_[stages], (size_t)cols});
    const double * p = a.data();
    const int64_t s0 = a.stride(0), s1 = a.stride(1);
    double * t = tmp_.data();
    for (int k = 0; k < stages; ++k) {
      int rows = ng_[k];
      if (!rows) continue;
      const double * pk = p + off_g_[k] * s0;
      for (int j = 0; j < cols; ++j)
        for (int i = 0; i < rows; ++i) t[i + j * rows] = pk[i * s0 + j * s1];
      setter(k, t, &qp_);
    }
  }

  // One solution field for all stages, out of (get) or into (set) the flat array v.
  void solution_field(const std::string & field, double * v, size_t size, bool get) {
    const int N = N_;
    if (field == "lam" || field == "t") {
      require_size(field, size, (size_t)off_c_[N + 1]);
      for (int k = 0; k <= N; ++k) {
        int m = off_c_[k + 1] - off_c_[k];
        if (!m) continue;
        struct blasfeo_dvec * sv = field == "lam" ? sol_.lam + k : sol_.t + k;
        if (get) blasfeo_unpack_dvec(m, sv, 0, v + off_c_[k], 1);
        else blasfeo_pack_dvec(m, v + off_c_[k], 1, sv, 0);
      }
      return;
    }
    if (field == "x") return uniform(field, v, size, N + 1, nx_, get, d_ocp_qp_sol_get_x, d_ocp_qp_sol_set_x);
    if (field == "u") return uniform(field, v, size, N, nu_, get, d_ocp_qp_sol_get_u, d_ocp_qp_sol_set_u);
    if (field == "pi") return uniform(field, v, size, N, nx_, get, d_ocp_qp_sol_get_pi, d_ocp_qp_sol_set_pi);
    struct Ragged {  // a field over the stages' boxes, rows or slacks
      std::vector<int> OcpQp::*sizes;
      std::vector<int> OcpQp::*off;
      bool last_stage;  // the field has a block at stage N
      SolGet g;
      SolSet s;
    };
    static const std::unordered_map<std::string, Ragged> ragged_fields = {
        {"lam_lbx", {&OcpQp::nbx_v_, &OcpQp::off_bx_, true, d_ocp_qp_sol_get_lam_lbx, d_ocp_qp_sol_set_lam_lbx}},
        {"lam_ubx", {&OcpQp::nbx_v_, &OcpQp::off_bx_, true, d_ocp_qp_sol_get_lam_ubx, d_ocp_qp_sol_set_lam_ubx}},
        {"lam_lbu", {&OcpQp::nbu_v_, &OcpQp::off_bu_, false, d_ocp_qp_sol_get_lam_lbu, d_ocp_qp_sol_set_lam_lbu}},
        {"lam_ubu", {&OcpQp::nbu_v_, &OcpQp::off_bu_, false, d_ocp_qp_sol_get_lam_ubu, d_ocp_qp_sol_set_lam_ubu}},
        {"lam_lg", {&OcpQp::ng_, &OcpQp::off_g_, true, d_ocp_qp_sol_get_lam_lg, d_ocp_qp_sol_set_lam_lg}},
        {"lam_ug", {&OcpQp::ng_, &OcpQp::off_g_, true, d_ocp_qp_sol_get_lam_ug, d_ocp_qp_sol_set_lam_ug}},
        {"sl", {&OcpQp::ns_v_, &OcpQp::off_s_, true, d_ocp_qp_sol_get_sl, d_ocp_qp_sol_set_sl}},
        {"su", {&OcpQp::ns_v_, &OcpQp::off_s_, true, d_ocp_qp_sol_get_su, d_ocp_qp_sol_set_su}},
        {"lam_ls", {&OcpQp::ns_v_, &OcpQp::off_s_, true, d_ocp_qp_sol_get_lam_ls, d_ocp_qp_sol_set_lam_ls}},
        {"lam_us", {&OcpQp::ns_v_, &OcpQp::off_s_, true, d_ocp_qp_sol_get_lam_us, d_ocp_qp_sol_set_lam_us}},
    };
    auto it = ragged_fields.find(field);
    if (it != ragged_fields.end()) {
      const Ragged & r = it->second;
      return ragged(field, v, size, this->*r.sizes, this->*r.off, r.last_stage ? N + 1 : N, get, r.g, r.s);
    }
    throw std::invalid_argument("unknown solution field '" + field + "'");
  }

  static void require_size(const std::string & field, size_t size, size_t expected) {
    if (size != expected)
      throw std::invalid_argument("solution field '" + field + "' needs a C-contiguous float64 array of " +
                                  std::to_string(expected) + " entries, got " + std::to_string(size));
  }

  void uniform(const std::string & field, double * v, size_t size, int stages, int n, bool get, SolGet g,
               SolSet s) {
    require_size(field, size, (size_t)stages * n);
    for (int k = 0; k < stages; ++k) get ? g(k, &sol_, v + (size_t)k * n) : s(k, v + (size_t)k * n, &sol_);
  }

  void ragged(const std::string & field, double * v, size_t size, const std::vector<int> & sizes,
              const std::vector<int> & off, int stages, bool get, SolGet g, SolSet s) {
    require_size(field, size, (size_t)off[stages]);
    for (int k = 0; k < stages; ++k) {
      if (!sizes[k]) continue;
      get ? g(k, &sol_, v + off[k]) : s(k, v + off[k], &sol_);
    }
  }

  int N_, nx_, nu_;
  std::vector<std::vector<int>> idxbx_, idxbu_;
  std::vector<int> ng_;
  std::vector<std::vector<int>> idxs_;
  std::vector<int> nx_v_, nu_v_, nbx_v_, nbu_v_, ns_v_;
  std::vector<int> off_bx_, off_bu_, off_g_, off_s_, off_c_;
  std::vector<double> tmp_, mask_;
  std::string mode_;
  int iter_max_ = 0, ws_stat_max_ = 0;
  Block dim_mem_, qp_mem_, sol_mem_, arg_mem_, ws_mem_;
  struct d_ocp_qp_dim dim_ {};
  struct d_ocp_qp qp_ {};
  struct d_ocp_qp_sol sol_ {};
  struct d_ocp_qp_ipm_arg arg_ {};
  struct d_ocp_qp_ipm_ws ws_ {};
};

NB_MODULE(_hpipm, m) {
  m.doc() = "HPIPM's Riccati interior-point OCP QP solver (memory allocated once, bulk NumPy setters/getters).";
  nb::class_<OcpQp>(m, "OcpQp")
      .def(nb::init<int, int, int, const std::vector<std::vector<int>> &, const std::vector<std::vector<int>> &,
                    const std::vector<int> &, const std::vector<std::vector<int>> &, const std::string &>(),
           nb::arg("N"), nb::arg("nx"), nb::arg("nu"), nb::arg("idxbx"), nb::arg("idxbu"), nb::arg("ng"),
           nb::arg("idxs"), nb::arg("mode") = "balance")
      .def("set", &OcpQp::set, nb::arg("field"), nb::arg("value"),
           "Write one QP field for all stages (stacked or concatenated, any strides).")
      .def("solve", &OcpQp::solve, "Run the IPM (GIL released): (status, iterations).")
      .def("residuals", &OcpQp::residuals, "(stat, eq, ineq, comp) infinity norms of the last solve.")
      .def("get", &OcpQp::get, nb::arg("field"), nb::arg("out").noconvert(),
           "Copy one solution field for all stages into a preallocated C-contiguous float64 array.")
      .def("set_solution", &OcpQp::set_solution, nb::arg("field"), nb::arg("value").noconvert(),
           "Write one solution field (the warm start) from a C-contiguous float64 array.")
      .def("set_mode", &OcpQp::set_mode, nb::arg("mode"))
      .def("set_int_option", &OcpQp::set_int_option, nb::arg("name"), nb::arg("value"))
      .def("set_float_option", &OcpQp::set_float_option, nb::arg("name"), nb::arg("value"))
      .def_prop_ro("N", &OcpQp::N)
      .def_prop_ro("nx", &OcpQp::nx)
      .def_prop_ro("nu", &OcpQp::nu)
      .def_prop_ro("nbx", &OcpQp::nbx)
      .def_prop_ro("nbu", &OcpQp::nbu)
      .def_prop_ro("ng", &OcpQp::ng)
      .def_prop_ro("ns", &OcpQp::ns)
      .def_prop_ro("mode", &OcpQp::mode)
      .def_prop_ro("iter_max", &OcpQp::iter_max)
      .def_prop_ro("n_constraints", &OcpQp::n_constraints)
      .def_prop_ro("constraint_offsets", &OcpQp::constraint_offsets);
}
