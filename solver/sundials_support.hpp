#pragma once
// Small RAII owners for SUNDIALS objects and a checked-call helper.
//
// Each integrator owns one SundialsContext (SUNContext is not thread-safe) and declares it as its
// first member, so that it outlives every vector, matrix, solver and integrator memory made from
// it (members are destroyed in reverse order of declaration).
// Nothing here aborts: a failed creation leaves a null handle that the owner checks.
#include <cmath>
#include <memory>
#include <string>

#include <Eigen/Core>

#include <nvector/nvector_serial.h>
#include <sundials/sundials_context.h>
#include <sundials/sundials_linearsolver.h>
#include <sundials/sundials_matrix.h>
#include <sundials/sundials_nonlinearsolver.h>
#include <sundials/sundials_nvector.h>

namespace qtraj::sun {

// Writes "<call> failed (flag <flag>)" to *message and returns false when flag < 0
// (SUNDIALS convention: negative = error, positive = warning or recoverable).
bool check(int flag, const char* call, std::string* message);
// Writes "<call> returned null" to *message when p is null.
bool check_ptr(const void* p, const char* call, std::string* message);

class Context {
 public:
  Context();
  ~Context();
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;
  bool ok() const { return ctx_ != nullptr; }
  SUNContext get() const { return ctx_; }
  operator SUNContext() const { return ctx_; }  // NOLINT: a handle, used as one

 private:
  SUNContext ctx_ = nullptr;
};

struct VectorDeleter {
  void operator()(N_Vector v) const { N_VDestroy(v); }
};
using Vector = std::unique_ptr<std::remove_pointer_t<N_Vector>, VectorDeleter>;
// A serial vector of length n (null on failure).
Vector make_serial_vector(int n, SUNContext ctx);
inline double* data(N_Vector v) { return N_VGetArrayPointer(v); }
inline const double* data(const Vector& v) { return N_VGetArrayPointer(v.get()); }
inline double* data(Vector& v) { return N_VGetArrayPointer(v.get()); }

// Replaces the arithmetic kernels of a serial vector (and of every vector later cloned from it)
// by compiled-in ones; results are those of nvector_serial up to round-off. The distribution's
// SUNDIALS is built without optimisation, and these kernels are most of CVODES' time on small
// systems (~20 instructions per entry and operation in the library). Returns false if v is not
// serial. The template version fixes the length at compile time (v must have N entries), which
// pays on CVODES' short vectors; the other one works for any length.
bool use_optimized_serial_ops(N_Vector v);
template <int N>
bool use_optimized_serial_ops(N_Vector v);

// An array of `count` vectors cloned from a template (N_VCloneVectorArray).
class VectorArray {
 public:
  VectorArray() = default;
  VectorArray(int count, N_Vector like);
  ~VectorArray();
  VectorArray(const VectorArray&) = delete;
  VectorArray& operator=(const VectorArray&) = delete;
  VectorArray(VectorArray&& o) noexcept { swap(o); }
  VectorArray& operator=(VectorArray&& o) noexcept { swap(o); return *this; }
  bool ok() const { return v_ != nullptr; }
  int size() const { return count_; }
  N_Vector* get() const { return v_; }
  N_Vector operator[](int i) const { return v_[i]; }

 private:
  void swap(VectorArray& o) noexcept { std::swap(v_, o.v_); std::swap(count_, o.count_); }
  N_Vector* v_ = nullptr;
  int count_ = 0;
};

struct MatrixDeleter {
  void operator()(SUNMatrix m) const { SUNMatDestroy(m); }
};
using Matrix = std::unique_ptr<std::remove_pointer_t<SUNMatrix>, MatrixDeleter>;

struct LinearSolverDeleter {
  void operator()(SUNLinearSolver s) const { SUNLinSolFree(s); }
};
using LinearSolver = std::unique_ptr<std::remove_pointer_t<SUNLinearSolver>, LinearSolverDeleter>;

struct NonlinearSolverDeleter {
  void operator()(SUNNonlinearSolver s) const { SUNNonlinSolFree(s); }
};
using NonlinearSolver =
    std::unique_ptr<std::remove_pointer_t<SUNNonlinearSolver>, NonlinearSolverDeleter>;

// CVODE(S) integrator memory (CVodeFree).
class CvodeMemory {
 public:
  CvodeMemory() = default;
  explicit CvodeMemory(void* mem) : mem_(mem) {}
  ~CvodeMemory();
  CvodeMemory(const CvodeMemory&) = delete;
  CvodeMemory& operator=(const CvodeMemory&) = delete;
  void* get() const { return mem_; }
  void reset(void* mem);  // frees the current memory, then owns mem

 private:
  void* mem_ = nullptr;
};

// ARKODE ERKStep integrator memory (ERKStepFree).
class ErkStepMemory {
 public:
  ErkStepMemory() = default;
  explicit ErkStepMemory(void* mem) : mem_(mem) {}
  ~ErkStepMemory();
  ErkStepMemory(const ErkStepMemory&) = delete;
  ErkStepMemory& operator=(const ErkStepMemory&) = delete;
  void* get() const { return mem_; }
  void reset(void* mem);  // frees the current memory, then owns mem

 private:
  void* mem_ = nullptr;
};

// ---------------------------------------------------------------------------------------------
namespace detail {

// Kernels with the semantics of nvector_serial.c. Every expression is element-wise (no
// temporaries), so an output aliasing an input, as SUNDIALS allows (z == x), is safe.
template <int N>
struct Kernels {
  using Vec = Eigen::Map<Eigen::Matrix<double, N, 1>>;
  using CVec = Eigen::Map<const Eigen::Matrix<double, N, 1>>;
  static Vec vec(N_Vector v) { return Vec(NV_DATA_S(v), NV_LENGTH_S(v)); }
  static CVec cvec(N_Vector v) { return CVec(NV_DATA_S(v), NV_LENGTH_S(v)); }

  static void linear_sum(double a, N_Vector x, double b, N_Vector y, N_Vector z) {
    vec(z) = a * cvec(x) + b * cvec(y);
  }
  static void constant(double c, N_Vector z) { vec(z).setConstant(c); }
  static void prod(N_Vector x, N_Vector y, N_Vector z) { vec(z) = cvec(x).cwiseProduct(cvec(y)); }
  static void div(N_Vector x, N_Vector y, N_Vector z) { vec(z) = cvec(x).cwiseQuotient(cvec(y)); }
  static void scale(double c, N_Vector x, N_Vector z) { vec(z) = c * cvec(x); }
  static void absolute(N_Vector x, N_Vector z) { vec(z) = cvec(x).cwiseAbs(); }
  static void inv(N_Vector x, N_Vector z) { vec(z) = cvec(x).cwiseInverse(); }
  static void add_const(N_Vector x, double b, N_Vector z) { vec(z) = cvec(x).array() + b; }
  static double dot_prod(N_Vector x, N_Vector y) { return cvec(x).dot(cvec(y)); }
  static double max_norm(N_Vector x) {
    return NV_LENGTH_S(x) > 0 ? cvec(x).template lpNorm<Eigen::Infinity>() : 0.0;
  }
  static double wsqr_sum(N_Vector x, N_Vector w) {
    return cvec(x).cwiseProduct(cvec(w)).squaredNorm();
  }
  static double wrms_norm(N_Vector x, N_Vector w) {
    return std::sqrt(wsqr_sum(x, w) / static_cast<double>(NV_LENGTH_S(x)));
  }
  static void compare(double c, N_Vector x, N_Vector z) {
    vec(z) = (cvec(x).array().abs() >= c).template cast<double>().matrix();
  }
  static int linear_combination(int nv, double* c, N_Vector* X, N_Vector z) {
    // z may be X[0]: scale it in place first, then accumulate the others.
    if (X[0] == z) {
      vec(z) *= c[0];
    } else {
      vec(z) = c[0] * cvec(X[0]);
    }
    for (int k = 1; k < nv; ++k) vec(z) += c[k] * cvec(X[k]);
    return 0;
  }
  static int scale_add_multi(int nv, double* a, N_Vector x, N_Vector* Y, N_Vector* Z) {
    for (int k = 0; k < nv; ++k) vec(Z[k]) = a[k] * cvec(x) + cvec(Y[k]);
    return 0;
  }
  static int dot_prod_multi(int nv, N_Vector x, N_Vector* Y, double* d) {
    for (int k = 0; k < nv; ++k) d[k] = dot_prod(x, Y[k]);
    return 0;
  }
  static int linear_sum_array(int nv, double a, N_Vector* X, double b, N_Vector* Y, N_Vector* Z) {
    for (int k = 0; k < nv; ++k) linear_sum(a, X[k], b, Y[k], Z[k]);
    return 0;
  }
  static int scale_array(int nv, double* c, N_Vector* X, N_Vector* Z) {
    for (int k = 0; k < nv; ++k) scale(c[k], X[k], Z[k]);
    return 0;
  }
  static int const_array(int nv, double c, N_Vector* Z) {
    for (int k = 0; k < nv; ++k) constant(c, Z[k]);
    return 0;
  }
  static int wrms_norm_array(int nv, N_Vector* X, N_Vector* W, double* nrm) {
    for (int k = 0; k < nv; ++k) nrm[k] = wrms_norm(X[k], W[k]);
    return 0;
  }
  // Z[j][i] = a[j] X[i] + Y[j][i]
  static int scale_add_multi_array(int nv, int ns, double* a, N_Vector* X, N_Vector** Y,
                                   N_Vector** Z) {
    for (int i = 0; i < nv; ++i)
      for (int j = 0; j < ns; ++j) vec(Z[j][i]) = a[j] * cvec(X[i]) + cvec(Y[j][i]);
    return 0;
  }
  // Z[i] = sum_j c[j] X[j][i]
  static int linear_combination_array(int nv, int ns, double* c, N_Vector** X, N_Vector* Z) {
    for (int i = 0; i < nv; ++i) {
      if (X[0][i] == Z[i]) {
        vec(Z[i]) *= c[0];
      } else {
        vec(Z[i]) = c[0] * cvec(X[0][i]);
      }
      for (int j = 1; j < ns; ++j) vec(Z[i]) += c[j] * cvec(X[j][i]);
    }
    return 0;
  }
};

template <int N>
bool install_kernels(N_Vector v) {
  if (!v || !v->ops || N_VGetVectorID(v) != SUNDIALS_NVEC_SERIAL) return false;
  if (N != Eigen::Dynamic && NV_LENGTH_S(v) != N) return false;
  using K = Kernels<N>;
  N_Vector_Ops o = v->ops;
  o->nvlinearsum = K::linear_sum;
  o->nvconst = K::constant;
  o->nvprod = K::prod;
  o->nvdiv = K::div;
  o->nvscale = K::scale;
  o->nvabs = K::absolute;
  o->nvinv = K::inv;
  o->nvaddconst = K::add_const;
  o->nvdotprod = K::dot_prod;
  o->nvmaxnorm = K::max_norm;
  o->nvwrmsnorm = K::wrms_norm;
  o->nvcompare = K::compare;
  o->nvlinearcombination = K::linear_combination;
  o->nvscaleaddmulti = K::scale_add_multi;
  o->nvdotprodmulti = K::dot_prod_multi;
  o->nvlinearsumvectorarray = K::linear_sum_array;
  o->nvscalevectorarray = K::scale_array;
  o->nvconstvectorarray = K::const_array;
  o->nvwrmsnormvectorarray = K::wrms_norm_array;
  o->nvscaleaddmultivectorarray = K::scale_add_multi_array;
  o->nvlinearcombinationvectorarray = K::linear_combination_array;
  o->nvdotprodlocal = K::dot_prod;
  o->nvmaxnormlocal = K::max_norm;
  o->nvwsqrsumlocal = K::wsqr_sum;
  return true;
}

}  // namespace detail

template <int N>
bool use_optimized_serial_ops(N_Vector v) {
  return detail::install_kernels<N>(v);
}

}  // namespace qtraj::sun
