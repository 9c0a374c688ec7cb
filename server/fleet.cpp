#include "server/fleet.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>

namespace qtraj::server {
namespace {

using json = nlohmann::json;

// Bracket depth of a JSON text (strings skipped), to refuse deep nesting before parsing it.
int json_depth(const std::string& s) {
  int depth = 0, worst = 0;
  bool in_string = false, escape = false;
  for (char c : s) {
    if (in_string) {
      if (escape) escape = false;
      else if (c == '\\') escape = true;
      else if (c == '"') in_string = false;
      continue;
    }
    if (c == '"') in_string = true;
    else if (c == '{' || c == '[') worst = std::max(worst, ++depth);
    else if (c == '}' || c == ']') --depth;
  }
  return worst;
}

constexpr size_t kMaxPoints = 20000;  // per stored plan (20 s at 1 kHz)

}  // namespace

double fleet_now() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

std::string FleetRegistry::prepare(std::string* task_text, double now, double start_time,
                                   FleetTag* tag, std::vector<std::string>* considered) {
  *tag = FleetTag{};
  considered->clear();
  if (task_text->find("\"fleet\"") == std::string::npos) return "";
  if (json_depth(*task_text) > 64) return "";  // the task parser refuses it with its own message
  json j = json::parse(*task_text, nullptr, false);
  if (j.is_discarded() || !j.is_object() || !j.contains("fleet")) return "";
  const json& f = j["fleet"];
  if (!f.is_object()) return "fleet: expected an object {\"name\", \"vehicle\", \"radius\", \"start_time\"}";
  auto text = [&](const char* key, std::string* out) -> std::string {
    auto it = f.find(key);
    if (it == f.end() || !it->is_string() || it->get<std::string>().empty() || it->get<std::string>().size() > 64)
      return std::string("fleet.") + key + ": expected a name of 1 to 64 characters";
    *out = it->get<std::string>();
    return "";
  };
  FleetTag t;
  if (std::string e = text("name", &t.fleet); !e.empty()) return e;
  if (std::string e = text("vehicle", &t.vehicle); !e.empty()) return e;
  auto r = f.find("radius");
  if (r == f.end() || !r->is_number() || !std::isfinite(r->get<double>()) || r->get<double>() < 0.0 ||
      r->get<double>() > 100.0)
    return "fleet.radius: expected a number in [0, 100] m";
  t.radius = r->get<double>();
  t.start_time = now;
  if (auto s = f.find("start_time"); s != f.end()) {
    if (!s->is_number() || !std::isfinite(s->get<double>())) return "fleet.start_time: expected a finite time, s";
    t.start_time = s->get<double>();
  }
  if (std::isfinite(start_time)) t.start_time = start_time;
  t.valid = true;
  json obstacles = j.contains("obstacles") ? j["obstacles"] : json::array();
  if (!obstacles.is_array()) return "";  // the task parser refuses it
  json names = json::array();
  {
    std::lock_guard<std::mutex> lk(mu_);
    expire(now);
    auto fl = fleets_.find(t.fleet);
    if (fl != fleets_.end())
      for (const auto& [vehicle, plan] : fl->second) {
        if (vehicle == t.vehicle || plan.t.empty()) continue;
        if (plan.start + plan.horizon < t.start_time) continue;  // over before this plan starts
        const double radius = plan.radius + t.radius;
        if (!(radius > 0.0)) continue;
        json tt = json::array(), cc = json::array();
        for (size_t k = 0; k < plan.t.size(); ++k) {
          tt.push_back(plan.start + plan.t[k] - t.start_time);
          cc.push_back({plan.p[3 * k], plan.p[3 * k + 1], plan.p[3 * k + 2]});
        }
        obstacles.push_back({{"name", "fleet vehicle " + vehicle},
                             {"radius", radius},
                             {"path", {{"t", tt}, {"center", cc}}}});
        names.push_back(vehicle);
        considered->push_back(vehicle);
      }
  }
  if (!considered->empty()) j["obstacles"] = obstacles;
  j["fleet"]["considered"] = names;
  j["fleet"]["start_time"] = t.start_time;
  *task_text = j.dump();
  *tag = t;
  return "";
}

void FleetRegistry::record(const FleetTag& tag, double horizon, const std::vector<double>& times,
                           const std::vector<double>& positions, double now) {
  if (!tag.valid || times.empty() || positions.size() != 3 * times.size() || !(horizon > 0.0)) return;
  Plan p;
  p.start = tag.start_time;
  p.horizon = horizon;
  p.radius = tag.radius;
  // At most kMaxPoints samples, evenly thinned, the last one kept.
  const size_t n = times.size();
  const size_t stride = (n + kMaxPoints - 1) / kMaxPoints;
  for (size_t k = 0; k < n; k += std::max<size_t>(stride, 1)) {
    p.t.push_back(times[k]);
    p.p.insert(p.p.end(), positions.begin() + 3 * k, positions.begin() + 3 * k + 3);
  }
  if (p.t.back() != times.back()) {
    p.t.push_back(times.back());
    p.p.insert(p.p.end(), positions.end() - 3, positions.end());
  }
  std::lock_guard<std::mutex> lk(mu_);
  expire(now);
  fleets_[tag.fleet][tag.vehicle] = std::move(p);
}

bool FleetRegistry::positions_of_trajectory(const std::string& trajectory_json, std::vector<double>* times,
                                            std::vector<double>* positions, double* horizon) {
  times->clear();
  positions->clear();
  if (json_depth(trajectory_json) > 64) return false;
  const json j = json::parse(trajectory_json, nullptr, false);
  if (j.is_discarded() || !j.is_object()) return false;
  const auto s = j.find("samples");
  const auto par = j.find("parameters");
  if (s == j.end() || !s->is_object() || par == j.end() || !par->is_object() || !par->contains("T")) return false;
  const json& t = (*s)["t"];
  const json& x = (*s)["x"];
  if (!t.is_array() || !x.is_array() || t.size() != x.size() || t.empty() || !(*par)["T"].is_number()) return false;
  *horizon = (*par)["T"].get<double>();
  for (size_t k = 0; k < t.size(); ++k) {
    if (!t[k].is_number() || !x[k].is_array() || x[k].size() < 3) return false;
    times->push_back(t[k].get<double>());
    for (int a = 0; a < 3; ++a) {
      if (!x[k][a].is_number()) return false;
      positions->push_back(x[k][a].get<double>());
    }
  }
  return true;
}

void FleetRegistry::forget(const FleetTag& tag) {
  if (!tag.valid) return;
  std::lock_guard<std::mutex> lk(mu_);
  auto fl = fleets_.find(tag.fleet);
  if (fl != fleets_.end()) fl->second.erase(tag.vehicle);
}

int FleetRegistry::live_plans(double now) {
  std::lock_guard<std::mutex> lk(mu_);
  expire(now);
  int n = 0;
  for (const auto& f : fleets_) n += static_cast<int>(f.second.size());
  return n;
}

void FleetRegistry::expire(double now) {
  for (auto f = fleets_.begin(); f != fleets_.end();) {
    for (auto v = f->second.begin(); v != f->second.end();)
      v = v->second.start + v->second.horizon < now ? f->second.erase(v) : std::next(v);
    f = f->second.empty() ? fleets_.erase(f) : std::next(f);
  }
}

}  // namespace qtraj::server
