#include "solver/sundials_support.hpp"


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

bool use_optimized_serial_ops(N_Vector v) { return detail::install_kernels<Eigen::Dynamic>(v); }

}  // namespace qtraj::sun
