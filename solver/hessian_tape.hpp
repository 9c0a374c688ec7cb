#pragma once
// Exact second derivatives by forward over reverse on a tape (the Hessian of the Lagrangian of
// the RK4 interval maps). Cost: about 3-5 times one first-order forward pass in nz directions,
// whatever nz, where forward over forward (Dual<Ad>, solver/autodiff.hpp) costs nz such passes.
//
//   TapeScalar  a value and the index of its node on the active tape (-1: a constant). Every
//               operation on non-constants appends one node: its (at most two) arguments, the
//               local first and second partials, and the node's tangent row d node / d z (nz).
//   HessianTape start(nz), leaf(value, k) for the inputs z_k, the computation in TapeScalar,
//               then hessian(seeds): H = d2/dz2 sum_s w_s out_s by one reverse sweep whose
//               adjoints carry their own tangents (second-order adjoints).
// One tape per integrator (per worker); the tape is made active for the calling thread only
// while it records (ActiveTape), so concurrent integrators never share one.
#include <cmath>
#include <algorithm>
#include <cstdint>
#include <utility>
#include <vector>

#include <Eigen/Core>

namespace qtraj {

class HessianTape {
 public:
  struct Node {
    int a = -1, b = -1;                       // argument nodes (-1: none; both: a leaf)
    double ca = 0.0, cb = 0.0;                // d node / d a, d node / d b
    double caa = 0.0, cab = 0.0, cbb = 0.0;   // second partials
    bool nonlinear = false;
  };

  void start(int nz) {
    nz_ = nz;
    nodes_.clear();
    leaves_.assign(nz, -1);
  }
  int nz() const { return nz_; }
  int size() const { return static_cast<int>(nodes_.size()); }

  // Input z_k: a node whose tangent is e_k.
  int leaf(int k) {
    nodes_.emplace_back();
    leaves_[k] = size() - 1;
    return size() - 1;
  }
  // A node with one argument (b < 0) or two.
  int push(int a, double ca, int b, double cb, double caa, double cab, double cbb) {
    Node n;
    n.a = a;
    n.b = b;
    n.ca = ca;
    n.cb = cb;
    n.caa = caa;
    n.cab = cab;
    n.cbb = cbb;
    n.nonlinear = caa != 0.0 || cab != 0.0 || cbb != 0.0;
    nodes_.push_back(n);
    return size() - 1;
  }

  // H (nz x nz) = d2/dz2 sum_s seeds[s].second * node(seeds[s].first): a forward sweep for the
  // tangents d node / d z, then one reverse sweep whose adjoints carry their tangents. Only the
  // inputs that reach a nonlinear node have Hessian rows (the others enter linearly: positions,
  // velocities, the controls of a rotor-speed model), so the sweeps carry those directions only,
  // in fixed-length loops. Not symmetrised: exact up to round-off.
  void hessian(const std::vector<std::pair<int, double>>& seeds, Eigen::Ref<Eigen::MatrixXd> H) {
    const int n = size();
    // Fold the scalings (c = alpha a: constant factors, negations, the RK4 weights) into the
    // nodes that use them: c's users take a with the partials scaled, and c drops out of both
    // sweeps. In tape order, so that a scaling of a scaling is folded already.
    auto scaling = [&](int a) { return a >= 0 && nodes_[a].a >= 0 && nodes_[a].b < 0 && !nodes_[a].nonlinear; };
    for (int i = 0; i < n; ++i) {
      Node& nd = nodes_[i];
      if (scaling(nd.a)) {
        const Node& s = nodes_[nd.a];
        nd.ca *= s.ca;
        nd.caa *= s.ca * s.ca;
        nd.cab *= s.ca;
        nd.a = s.a;
      }
      if (scaling(nd.b)) {
        const Node& s = nodes_[nd.b];
        nd.cb *= s.ca;
        nd.cbb *= s.ca * s.ca;
        nd.cab *= s.ca;
        nd.b = s.a;
      }
    }
    live_.assign(n, 0);
    bar_.assign(n, 0.0);
    for (auto s : seeds) {
      if (s.first < 0 || s.second == 0.0) continue;
      if (scaling(s.first)) {
        s.second *= nodes_[s.first].ca;
        s.first = nodes_[s.first].a;
      }
      bar_[s.first] += s.second;
      live_[s.first] = 1;
    }
    for (int i = n - 1; i >= 0; --i) {
      if (!live_[i]) continue;
      const Node& nd = nodes_[i];
      if (nd.a >= 0) live_[nd.a] = 1;
      if (nd.b >= 0) live_[nd.b] = 1;
    }
    // The inputs each live node depends on (bit k: z_k), and those that reach a nonlinear node.
    columns_.clear();
    if (nz_ <= 64) {
      mask_.assign(n, 0);
      std::uint64_t active = 0;
      for (int k = 0; k < nz_; ++k)
        if (leaves_[k] >= 0) mask_[leaves_[k]] |= std::uint64_t{1} << k;
      for (int i = 0; i < n; ++i) {
        if (!live_[i]) continue;
        const Node& nd = nodes_[i];
        if (nd.a < 0) continue;
        const std::uint64_t ma = mask_[nd.a], mb = nd.b >= 0 ? mask_[nd.b] : 0;
        mask_[i] = ma | mb;
        if (nd.caa != 0.0 || nd.cab != 0.0) active |= ma;
        if (nd.cbb != 0.0 || nd.cab != 0.0) active |= mb;
      }
      for (int k = 0; k < nz_; ++k)
        if (leaves_[k] >= 0 && (active >> k & 1u)) columns_.push_back(k);
    } else {
      for (int k = 0; k < nz_; ++k)
        if (leaves_[k] >= 0) columns_.push_back(k);
    }
    const int m = static_cast<int>(columns_.size());
    H.setZero();
    if (m == 0) return;
    if (m <= 8) sweep<8>(m);
    else if (m <= 12) sweep<12>(m);
    else if (m <= 16) sweep<16>(m);
    else if (m <= 20) sweep<20>(m);
    else if (m <= 24) sweep<24>(m);
    else if (m <= 32) sweep<32>(m);
    else if (m <= 48) sweep<48>(m);
    else sweep<-1>(m);
    const int w = width_;
    for (int r = 0; r < m; ++r) {
      const int leaf = leaves_[columns_[r]];
      const double* d = &dbar_[static_cast<size_t>(leaf) * w];
      for (int c = 0; c < m; ++c) H(columns_[r], columns_[c]) = dlive_[leaf] ? d[c] : 0.0;
    }
  }


  // The tangent and second-order adjoint sweeps in N (>= m) directions, the first m of which are
  // columns_ (the rest stay zero); N = -1: m at run time.
  template <int N>
  void sweep(int m) {
    const int nz = N > 0 ? N : m;
    width_ = nz;
    const int n = size();
    tangent_.resize(static_cast<size_t>(n) * nz);
    // Leaves: e_r for the r-th of columns_, zero for the inputs without Hessian rows.
    for (int k = 0; k < nz_; ++k)
      if (leaves_[k] >= 0) std::fill_n(&tangent_[static_cast<size_t>(leaves_[k]) * nz], nz, 0.0);
    for (int r = 0; r < m; ++r) tangent_[static_cast<size_t>(leaves_[columns_[r]]) * nz + r] = 1.0;
    for (int i = 0; i < n; ++i) {
      if (!live_[i]) continue;
      const Node& nd = nodes_[i];
      if (nd.a < 0) continue;
      double* __restrict t = &tangent_[static_cast<size_t>(i) * nz];
      const double* __restrict ta = &tangent_[static_cast<size_t>(nd.a) * nz];
      const double* __restrict tb = &tangent_[static_cast<size_t>(nd.b < 0 ? nd.a : nd.b) * nz];
      const double cb = nd.b < 0 ? 0.0 : nd.cb;
      set2<N>(nz, nd.ca, ta, cb, tb, t);
    }
    // dbar_i = d bar_i / d z; dlive_: dbar_i may be non-zero. A row is zeroed when it is first
    // reached (row(k) below), not the whole n x nz array up front: most nodes' rows stay unused.
    dbar_.resize(static_cast<size_t>(n) * nz);
    dlive_.assign(n, 0);
    auto row = [&](int k) {
      double* r = &dbar_[static_cast<size_t>(k) * nz];
      if (!dlive_[k]) {
        std::fill_n(r, nz, 0.0);
        dlive_[k] = 1;
      }
      return r;
    };
    for (int i = n - 1; i >= 0; --i) {
      if (!live_[i]) continue;
      const Node& nd = nodes_[i];
      if (nd.a < 0) continue;  // a leaf
      const double w = bar_[i];
      const bool second = nd.nonlinear && w != 0.0;
      bar_[nd.a] += w * nd.ca;
      if (nd.b >= 0) bar_[nd.b] += w * nd.cb;
      if (!second && !dlive_[i]) continue;
      // Adjoint of a: w ca; its tangent: ca dbar_i + w (caa t_a + cab t_b); the same for b. The
      // rows never overlap (a, b < i; dbar and tangents apart) but when a == b (x * x): then
      // the two updates are one.
      const double* __restrict di = row(i);
      const double* __restrict ta = &tangent_[static_cast<size_t>(nd.a) * nz];
      double* __restrict da = row(nd.a);
      const double aa = second ? w * nd.caa : 0.0, ab = second ? w * nd.cab : 0.0,
                   bb = second ? w * nd.cbb : 0.0;
      if (nd.b < 0) {
        axpy2<N>(nz, nd.ca, di, aa, ta, da);
        continue;
      }
      if (nd.b == nd.a) {
        axpy2<N>(nz, nd.ca + nd.cb, di, aa + 2.0 * ab + bb, ta, da);
        continue;
      }
      const double* __restrict tb = &tangent_[static_cast<size_t>(nd.b) * nz];
      double* __restrict db = row(nd.b);
      if (second) {
        axpy3<N>(nz, nd.ca, di, aa, ta, ab, tb, da);
        axpy3<N>(nz, nd.cb, di, ab, ta, bb, tb, db);
      } else {
        axpy1<N>(nz, nd.ca, di, da);
        axpy1<N>(nz, nd.cb, di, db);
      }
    }
  }

  // Row operations on rows that do not overlap (the output apart from the inputs), in loops the
  // compiler vectorises.
  template <int N>
  static void set2(int nz, double a, const double* __restrict x, double b, const double* __restrict v,
                   double* __restrict y) {
    for (int k = 0; k < (N > 0 ? N : nz); ++k) y[k] = a * x[k] + b * v[k];
  }
  template <int N>
  static void axpy1(int nz, double a, const double* __restrict x, double* __restrict y) {
    for (int k = 0; k < (N > 0 ? N : nz); ++k) y[k] += a * x[k];
  }
  template <int N>
  static void axpy3(int nz, double a, const double* __restrict x, double b, const double* __restrict v,
                    double c, const double* __restrict w, double* __restrict y) {
    for (int k = 0; k < (N > 0 ? N : nz); ++k) y[k] += a * x[k] + b * v[k] + c * w[k];
  }
  template <int N>
  static void axpy2(int nz, double a, const double* __restrict x, double b, const double* __restrict v,
                    double* __restrict y) {
    for (int k = 0; k < (N > 0 ? N : nz); ++k) y[k] += a * x[k] + b * v[k];
  }

 private:
  int nz_ = 0;
  std::vector<Node> nodes_;
  std::vector<int> leaves_;
  std::vector<double> tangent_;  // size() x nz, live nodes only
  std::vector<double> bar_, dbar_;
  std::vector<char> live_, dlive_;
  std::vector<std::uint64_t> mask_;
  std::vector<int> columns_;  // the inputs with Hessian rows
  int width_ = 0;             // the sweeps' number of directions
};

// The tape the calling thread records on (set by ActiveTape).
inline thread_local HessianTape* g_active_tape = nullptr;

class ActiveTape {
 public:
  explicit ActiveTape(HessianTape& t) : previous_(g_active_tape) { g_active_tape = &t; }
  ~ActiveTape() { g_active_tape = previous_; }
  ActiveTape(const ActiveTape&) = delete;
  ActiveTape& operator=(const ActiveTape&) = delete;

 private:
  HessianTape* previous_;
};

struct TapeScalar {
  double v = 0.0;
  int i = -1;  // node on the active tape, -1: a constant
  TapeScalar() = default;
  TapeScalar(double a) : v(a) {}  // NOLINT: implicit from constants, as a scalar should be
  TapeScalar(double a, int node) : v(a), i(node) {}

  static TapeScalar input(double value, int k) { return {value, g_active_tape->leaf(k)}; }

  // c = f(a): first and second derivatives f1, f2 at a.
  static TapeScalar unary(double c, const TapeScalar& a, double f1, double f2) {
    if (a.i < 0) return TapeScalar(c);
    return {c, g_active_tape->push(a.i, f1, -1, 0.0, f2, 0.0, 0.0)};
  }
  static TapeScalar binary(double c, const TapeScalar& a, const TapeScalar& b, double ca, double cb,
                           double caa, double cab, double cbb) {
    if (a.i < 0 && b.i < 0) return TapeScalar(c);
    if (b.i < 0) return {c, g_active_tape->push(a.i, ca, -1, 0.0, caa, 0.0, 0.0)};
    if (a.i < 0) return {c, g_active_tape->push(b.i, cb, -1, 0.0, cbb, 0.0, 0.0)};
    return {c, g_active_tape->push(a.i, ca, b.i, cb, caa, cab, cbb)};
  }

  TapeScalar& operator+=(const TapeScalar& o) { return *this = *this + o; }
  TapeScalar& operator-=(const TapeScalar& o) { return *this = *this - o; }
  TapeScalar& operator*=(const TapeScalar& o) { return *this = *this * o; }
  TapeScalar& operator/=(const TapeScalar& o) { return *this = *this / o; }

  friend TapeScalar operator+(const TapeScalar& a, const TapeScalar& b) {
    if (b.i < 0 && b.v == 0.0) return a;
    if (a.i < 0 && a.v == 0.0) return b;
    return binary(a.v + b.v, a, b, 1.0, 1.0, 0.0, 0.0, 0.0);
  }
  friend TapeScalar operator-(const TapeScalar& a, const TapeScalar& b) {
    if (b.i < 0 && b.v == 0.0) return a;
    return binary(a.v - b.v, a, b, 1.0, -1.0, 0.0, 0.0, 0.0);
  }
  friend TapeScalar operator-(const TapeScalar& a) { return unary(-a.v, a, -1.0, 0.0); }
  friend TapeScalar operator*(const TapeScalar& a, const TapeScalar& b) {
    if ((a.i < 0 && a.v == 0.0) || (b.i < 0 && b.v == 0.0)) return TapeScalar(a.v * b.v);
    if (b.i < 0 && b.v == 1.0) return a;
    if (a.i < 0 && a.v == 1.0) return b;
    return binary(a.v * b.v, a, b, b.v, a.v, 0.0, 1.0, 0.0);
  }
  friend TapeScalar operator/(const TapeScalar& a, const TapeScalar& b) {
    const double q = a.v / b.v, r = 1.0 / b.v;
    if (b.i < 0) return b.v == 1.0 ? a : unary(q, a, r, 0.0);
    // d/da = 1/b, d/db = -a/b^2, d2/dadb = -1/b^2, d2/db2 = 2a/b^3
    return binary(q, a, b, r, -q * r, 0.0, -r * r, 2.0 * q * r * r);
  }
  friend TapeScalar operator+(const TapeScalar& a, double b) { return a + TapeScalar(b); }
  friend TapeScalar operator+(double b, const TapeScalar& a) { return TapeScalar(b) + a; }
  friend TapeScalar operator-(const TapeScalar& a, double b) { return a - TapeScalar(b); }
  friend TapeScalar operator-(double b, const TapeScalar& a) { return TapeScalar(b) - a; }
  friend TapeScalar operator*(const TapeScalar& a, double b) { return a * TapeScalar(b); }
  friend TapeScalar operator*(double b, const TapeScalar& a) { return TapeScalar(b) * a; }
  friend TapeScalar operator/(const TapeScalar& a, double b) { return a / TapeScalar(b); }
  friend TapeScalar operator/(double b, const TapeScalar& a) { return TapeScalar(b) / a; }
  friend bool operator<(const TapeScalar& a, double b) { return a.v < b; }
  friend bool operator>(const TapeScalar& a, double b) { return a.v > b; }
  friend bool operator<=(const TapeScalar& a, double b) { return a.v <= b; }
  friend bool operator>=(const TapeScalar& a, double b) { return a.v >= b; }
  friend bool operator<(const TapeScalar& a, const TapeScalar& b) { return a.v < b.v; }
  friend bool operator>(const TapeScalar& a, const TapeScalar& b) { return a.v > b.v; }
  friend TapeScalar sin(const TapeScalar& a) {
    const double s = std::sin(a.v), c = std::cos(a.v);
    return unary(s, a, c, -s);
  }
  friend TapeScalar cos(const TapeScalar& a) {
    const double s = std::sin(a.v), c = std::cos(a.v);
    return unary(c, a, -s, -c);
  }
  friend TapeScalar exp(const TapeScalar& a) {
    const double e = std::exp(a.v);
    return unary(e, a, e, e);
  }
  friend TapeScalar sqrt(const TapeScalar& a) {
    const double s = std::sqrt(a.v);
    return unary(s, a, 0.5 / s, -0.25 / (s * a.v));
  }
  friend TapeScalar tan(const TapeScalar& a) {
    const double t = std::tan(a.v), sec2 = 1.0 + t * t;
    return unary(t, a, sec2, 2.0 * t * sec2);
  }
};

inline double value_of(const TapeScalar& a) { return a.v; }

}  // namespace qtraj
