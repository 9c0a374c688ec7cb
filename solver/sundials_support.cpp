#include "solver/sundials_support.hpp"

#include <algorithm>
#include <cmath>

#include <Eigen/Core>

#include <arkode/arkode_erkstep.h>
#include <cvodes/cvodes.h>

namespace qtraj::sun {

bool check(int flag, const char* call, std::string* message) {
  if (flag >= 0) return true;
  if (message) *message = std::string(call) + " failed (flag " + std::to_string(flag) + ")";
  return false;
}

bool check_ptr(const void* p, const char* call, std::string* message) {
  if (p) return true;
  if (message) *message = std::string(call) + " returned null";
  return false;
}

Context::Context() {
  if (SUNContext_Create(nullptr, &ctx_) != 0) ctx_ = nullptr;
}

Context::~Context() {
  if (ctx_) SUNContext_Free(&ctx_);
}

Vector make_serial_vector(int n, SUNContext ctx) {
  if (!ctx || n < 0) return Vector();
  return Vector(N_VNew_Serial(n, ctx));
}

VectorArray::VectorArray(int count, N_Vector like) {
  if (count <= 0 || !like) return;
  v_ = N_VCloneVectorArray(count, like);
  if (v_) count_ = count;
}

VectorArray::~VectorArray() {
  if (v_) N_VDestroyVectorArray(v_, count_);
}

CvodeMemory::~CvodeMemory() { reset(nullptr); }

void CvodeMemory::reset(void* mem) {
  if (mem_) CVodeFree(&mem_);
  mem_ = mem;
}

ErkStepMemory::~ErkStepMemory() { reset(nullptr); }

void ErkStepMemory::reset(void* mem) {
  if (mem_) ERKStepFree(&mem_);
  mem_ = mem;
}

}  // namespace qtraj::sun

// ---------------------------------------------------------------------------------------------
// Optimised serial kernels (same semantics as nvector_serial.c, element by element, so that the
// aliasing SUNDIALS allows, e.g. z == x, is safe).
namespace qtraj::sun {
namespace {

using Vec = Eigen::Map<Eigen::VectorXd>;
using CVec = Eigen::Map<const Eigen::VectorXd>;
inline Vec vec(N_Vector v) { return Vec(NV_DATA_S(v), NV_LENGTH_S(v)); }
inline CVec cvec(N_Vector v) { return CVec(NV_DATA_S(v), NV_LENGTH_S(v)); }
inline sunindextype len(N_Vector v) { return NV_LENGTH_S(v); }
inline double* dat(N_Vector v) { return NV_DATA_S(v); }

// Element-wise expressions: Eigen evaluates them element by element (no temporaries), so an
// output aliasing an input is safe.
void linear_sum(double a, N_Vector x, double b, N_Vector y, N_Vector z) {
  vec(z) = a * cvec(x) + b * cvec(y);
}
void constant(double c, N_Vector z) { vec(z).setConstant(c); }
void prod(N_Vector x, N_Vector y, N_Vector z) {
  vec(z) = cvec(x).cwiseProduct(cvec(y));
}
void div(N_Vector x, N_Vector y, N_Vector z) { vec(z) = cvec(x).cwiseQuotient(cvec(y)); }
void scale(double c, N_Vector x, N_Vector z) { vec(z) = c * cvec(x); }
void absolute(N_Vector x, N_Vector z) { vec(z) = cvec(x).cwiseAbs(); }
void inv(N_Vector x, N_Vector z) { vec(z) = cvec(x).cwiseInverse(); }
void add_const(N_Vector x, double b, N_Vector z) { vec(z) = cvec(x).array() + b; }
double dot_prod(N_Vector x, N_Vector y) { return cvec(x).dot(cvec(y)); }
double max_norm(N_Vector x) { return len(x) > 0 ? cvec(x).lpNorm<Eigen::Infinity>() : 0.0; }
double wsqr_sum(N_Vector x, N_Vector w) { return cvec(x).cwiseProduct(cvec(w)).squaredNorm(); }
double wrms_norm(N_Vector x, N_Vector w) {
  return std::sqrt(wsqr_sum(x, w) / static_cast<double>(len(x)));
}
void compare(double c, N_Vector x, N_Vector z) {
  vec(z) = (cvec(x).array().abs() >= c).cast<double>().matrix();
}
int linear_combination(int nv, double* c, N_Vector* X, N_Vector z) {
  double* zd = dat(z);
  const sunindextype n = len(z);
  for (sunindextype i = 0; i < n; ++i) {
    double s = 0.0;
    for (int k = 0; k < nv; ++k) s += c[k] * dat(X[k])[i];
    zd[i] = s;
  }
  return 0;
}
int scale_add_multi(int nv, double* a, N_Vector x, N_Vector* Y, N_Vector* Z) {
  const double* xd = dat(x);
  const sunindextype n = len(x);
  for (int k = 0; k < nv; ++k) {
    Vec(dat(Z[k]), n) = a[k] * CVec(xd, n) + CVec(dat(Y[k]), n);
  }
  return 0;
}
int dot_prod_multi(int nv, N_Vector x, N_Vector* Y, double* d) {
  for (int k = 0; k < nv; ++k) d[k] = dot_prod(x, Y[k]);
  return 0;
}
int linear_sum_array(int nv, double a, N_Vector* X, double b, N_Vector* Y, N_Vector* Z) {
  for (int k = 0; k < nv; ++k) linear_sum(a, X[k], b, Y[k], Z[k]);
  return 0;
}
int scale_array(int nv, double* c, N_Vector* X, N_Vector* Z) {
  for (int k = 0; k < nv; ++k) scale(c[k], X[k], Z[k]);
  return 0;
}
int const_array(int nv, double c, N_Vector* Z) {
  for (int k = 0; k < nv; ++k) constant(c, Z[k]);
  return 0;
}
int wrms_norm_array(int nv, N_Vector* X, N_Vector* W, double* nrm) {
  for (int k = 0; k < nv; ++k) nrm[k] = wrms_norm(X[k], W[k]);
  return 0;
}
int scale_add_multi_array(int nv, int ns, double* a, N_Vector* X, N_Vector** Y, N_Vector** Z) {
  // Z[j][i] = a[j] X[i] + Y[j][i]
  for (int i = 0; i < nv; ++i) {
    const double* xd = dat(X[i]);
    const sunindextype n = len(X[i]);
    for (int j = 0; j < ns; ++j) {
      Vec(dat(Z[j][i]), n) = a[j] * CVec(xd, n) + CVec(dat(Y[j][i]), n);
    }
  }
  return 0;
}
int linear_combination_array(int nv, int ns, double* c, N_Vector** X, N_Vector* Z) {
  // Z[i] = sum_j c[j] X[j][i]
  for (int i = 0; i < nv; ++i) {
    double* zd = dat(Z[i]);
    const sunindextype n = len(Z[i]);
    for (sunindextype e = 0; e < n; ++e) {
      double s = 0.0;
      for (int j = 0; j < ns; ++j) s += c[j] * dat(X[j][i])[e];
      zd[e] = s;
    }
  }
  return 0;
}

}  // namespace

bool use_optimized_serial_ops(N_Vector v) {
  if (!v || !v->ops || N_VGetVectorID(v) != SUNDIALS_NVEC_SERIAL) return false;
  N_Vector_Ops o = v->ops;
  o->nvlinearsum = linear_sum;
  o->nvconst = constant;
  o->nvprod = prod;
  o->nvdiv = div;
  o->nvscale = scale;
  o->nvabs = absolute;
  o->nvinv = inv;
  o->nvaddconst = add_const;
  o->nvdotprod = dot_prod;
  o->nvmaxnorm = max_norm;
  o->nvwrmsnorm = wrms_norm;
  o->nvcompare = compare;
  o->nvlinearcombination = linear_combination;
  o->nvscaleaddmulti = scale_add_multi;
  o->nvdotprodmulti = dot_prod_multi;
  o->nvlinearsumvectorarray = linear_sum_array;
  o->nvscalevectorarray = scale_array;
  o->nvconstvectorarray = const_array;
  o->nvwrmsnormvectorarray = wrms_norm_array;
  o->nvscaleaddmultivectorarray = scale_add_multi_array;
  o->nvlinearcombinationvectorarray = linear_combination_array;
  o->nvdotprodlocal = dot_prod;
  o->nvmaxnormlocal = max_norm;
  o->nvwsqrsumlocal = wsqr_sum;
  return true;
}

}  // namespace qtraj::sun
