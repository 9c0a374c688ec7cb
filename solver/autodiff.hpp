#pragma once
// Scalar types for exact derivatives of the templated models and integrators.
//   Ad   : forward mode, up to kMaxDirections directions (Eigen AutoDiff, no heap allocation).
//   Dual : one extra forward direction on top of any scalar; Dual<Ad> gives second derivatives
//          (forward over forward), used for the exact Hessian of the Lagrangian.
#include <cmath>
#include <Eigen/Core>
#include <unsupported/Eigen/AutoDiff>

namespace qtraj {

constexpr int kMaxDirections = 48;
using AdVector = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxDirections, 1>;
using Ad = Eigen::AutoDiffScalar<AdVector>;

template <class T>
struct Dual {
  T v;  // value
  T d;  // derivative along the extra direction
  Dual() : v(0.0), d(0.0) {}
  Dual(double a) : v(a), d(0.0 * v) {}  // NOLINT: implicit from constants, as a scalar should be
  Dual(const T& a, const T& b) : v(a), d(b) {}
  Dual& operator+=(const Dual& o) { v += o.v; d += o.d; return *this; }
  Dual& operator-=(const Dual& o) { v -= o.v; d -= o.d; return *this; }
  Dual& operator*=(const Dual& o) { *this = *this * o; return *this; }
  Dual& operator/=(const Dual& o) { *this = *this / o; return *this; }
  friend Dual operator+(const Dual& a, const Dual& b) { return {a.v + b.v, a.d + b.d}; }
  friend Dual operator-(const Dual& a, const Dual& b) { return {a.v - b.v, a.d - b.d}; }
  friend Dual operator-(const Dual& a) { return {-a.v, -a.d}; }
  friend Dual operator*(const Dual& a, const Dual& b) { return {a.v * b.v, a.d * b.v + a.v * b.d}; }
  friend Dual operator/(const Dual& a, const Dual& b) {
    T q = a.v / b.v;
    return {q, (a.d - q * b.d) / b.v};
  }
  friend Dual operator+(const Dual& a, double b) { return {a.v + b, a.d}; }
  friend Dual operator+(double b, const Dual& a) { return {a.v + b, a.d}; }
  friend Dual operator-(const Dual& a, double b) { return {a.v - b, a.d}; }
  friend Dual operator-(double b, const Dual& a) { return {b - a.v, -a.d}; }
  friend Dual operator*(const Dual& a, double b) { return {a.v * b, a.d * b}; }
  friend Dual operator*(double b, const Dual& a) { return {a.v * b, a.d * b}; }
  friend Dual operator/(const Dual& a, double b) { return {a.v / b, a.d / b}; }
  friend Dual operator/(double b, const Dual& a) { return Dual(b) / a; }
  friend bool operator<(const Dual& a, double b) { return a.v < b; }
  friend bool operator>(const Dual& a, double b) { return a.v > b; }
  friend bool operator<=(const Dual& a, double b) { return a.v <= b; }
  friend bool operator>=(const Dual& a, double b) { return a.v >= b; }
  friend bool operator<(const Dual& a, const Dual& b) { return a.v < b.v; }
  friend bool operator>(const Dual& a, const Dual& b) { return a.v > b.v; }
  friend Dual sin(const Dual& a) { using std::cos; using std::sin; return {sin(a.v), cos(a.v) * a.d}; }
  friend Dual cos(const Dual& a) { using std::cos; using std::sin; return {cos(a.v), -sin(a.v) * a.d}; }
  friend Dual exp(const Dual& a) { using std::exp; T e = exp(a.v); return {e, e * a.d}; }
  friend Dual sqrt(const Dual& a) { using std::sqrt; T s = sqrt(a.v); return {s, a.d / (2.0 * s)}; }
  friend Dual tan(const Dual& a) { using std::cos; using std::tan; T c = cos(a.v); return {tan(a.v), a.d / (c * c)}; }
};

using Ad2 = Dual<Ad>;

inline double value_of(double a) { return a; }
inline double value_of(const Ad& a) { return a.value(); }
template <class T>
double value_of(const Dual<T>& a) { return value_of(a.v); }

}  // namespace qtraj
