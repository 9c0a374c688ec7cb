#include "server/check_figures.hpp"

#include <cmath>

#include <nlohmann/json.hpp>

namespace qtraj::server {
namespace {

double number(const nlohmann::json& o, const char* key) {
  if (!o.is_object()) return 0.0;
  const auto it = o.find(key);
  if (it == o.end() || !it->is_number()) return 0.0;
  const double v = it->get<double>();
  return std::isfinite(v) ? v : 0.0;
}

}  // namespace

CheckFigures check_figures_from_json(const nlohmann::json& check) {
  CheckFigures c;
  if (!check.is_object()) return c;
  c.rate_hz = number(check, "rate_hz");
  c.max_continuity_defect = number(check, "max_continuity_defect");
  const auto obstacles = check.find("obstacles");
  if (obstacles != check.end() && obstacles->is_array()) {
    for (const auto& o : *obstacles) {
      c.margin_nodes_m.push_back(number(o, "min_margin_nodes_m"));
      c.margin_dense_m.push_back(number(o, "min_margin_dense_m"));
    }
  }
  if (!c.margin_nodes_m.empty()) {
    c.min_margin_nodes_m = number(check, "min_obstacle_margin_nodes_m");
    c.min_margin_dense_m = number(check, "min_obstacle_margin_dense_m");
  }
  return c;
}

}  // namespace qtraj::server
