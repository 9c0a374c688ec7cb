#include "task/mpc_settings.hpp"

#include <cmath>
#include <string>

#include "task/task.hpp"

namespace qtraj {
namespace {

double number(const nlohmann::json& v, const std::string& field) {
  if (!v.is_number()) throw TaskError(field, "expected a number, got " + std::string(v.type_name()));
  const double d = v.get<double>();
  if (!std::isfinite(d)) throw TaskError(field, "must be finite");
  return d;
}

}  // namespace

MpcSettings parse_mpc_settings(const nlohmann::json& m) {
  MpcSettings s;
  if (!m.is_object()) throw TaskError("mpc", "expected an object");
  for (auto it = m.begin(); it != m.end(); ++it) {
    const std::string& k = it.key();
    const std::string f = "mpc." + k;
    if (k == "max_iterations") {
      const double v = number(*it, f);
      if (v < 1 || v > 10000 || v != std::floor(v)) throw TaskError(f, "must be an integer in [1, 10000]");
      s.max_iterations = static_cast<int>(v);
    } else if (k == "control_period") {
      s.control_period = number(*it, f);
      if (!(s.control_period > 0)) throw TaskError(f, "must be > 0");
    } else if (k == "duration") {
      s.duration = number(*it, f);
      if (!(s.duration > 0)) throw TaskError(f, "must be > 0");
    } else if (k == "warm_start_multipliers") {
      if (!it->is_boolean()) throw TaskError(f, "expected true or false");
      s.warm_start_multipliers = it->get<bool>();
    } else if (k == "feedback") {
      if (!it->is_string() || (*it != "advanced-step" && *it != "qp"))
        throw TaskError(f, "expected \"advanced-step\" or \"qp\"");
      s.advanced_step = *it == "advanced-step";
    } else if (k == "disturbances") {
      if (!it->is_array()) throw TaskError(f, "expected an array");
      for (size_t i = 0; i < it->size(); ++i) {
        const auto& d = (*it)[i];
        const std::string fi = f + "[" + std::to_string(i) + "]";
        if (!d.is_object()) throw TaskError(fi, "expected an object {start, end, force}");
        Disturbance dist;
        for (auto jt = d.begin(); jt != d.end(); ++jt) {
          const std::string fk = fi + "." + jt.key();
          if (jt.key() == "start") dist.start = number(*jt, fk);
          else if (jt.key() == "end") dist.end = number(*jt, fk);
          else if (jt.key() == "force") {
            if (!jt->is_array() || jt->size() != 3) throw TaskError(fk, "expected [fx, fy, fz] in N");
            for (int a = 0; a < 3; ++a) dist.force[a] = number((*jt)[a], fk + "[" + std::to_string(a) + "]");
          } else {
            throw TaskError(fk, "unknown key (a disturbance accepts start, end, force)");
          }
        }
        if (!(dist.end > dist.start)) throw TaskError(fi + ".end", "must be > start");
        s.disturbances.push_back(dist);
      }
    } else {
      throw TaskError(f, "unknown key (mpc accepts max_iterations, control_period, duration, "
                         "warm_start_multipliers, feedback, disturbances)");
    }
  }
  return s;
}

Eigen::Vector3d disturbance_at(const MpcSettings& s, double t) {
  Eigen::Vector3d f = Eigen::Vector3d::Zero();
  for (const auto& d : s.disturbances)
    if (t >= d.start && t < d.end) f += d.force;
  return f;
}

}  // namespace qtraj
