#pragma once
// Fleet separation on a shared server (docs/service.md "Fleets"). A plan or MPC OPEN whose task
// has a "fleet" section {"name", "vehicle", "radius", "start_time"} is planned around every other
// live plan and MPC session of the same fleet that this server answered: each becomes a moving
// sphere (radius: the two vehicles' radii together) along that vehicle's planned positions, added
// to the task's obstacles before a worker sees it, so the path-safety refinement holds it on the
// dense path like any obstacle. No other server or client has to cooperate.
//
// Times: one clock shared by the fleet. A plan starts at its task's fleet.start_time (s; default:
// the server's UNIX time when the request arrived); an MPC session's plan starts at the request's
// time_s. A stored plan is live until its start + its horizon. Only positions (state entries
// 0..2, the carrier's centre) are shared. Thread-safe.
#include <map>
#include <mutex>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace qtraj::server {

struct FleetTag {
  std::string fleet, vehicle;
  double radius = 0.0;      // m
  double start_time = 0.0;  // s, fleet clock
  bool valid = false;
};

class FleetRegistry {
 public:
  // Reads the task's fleet section (none: tag.valid false and the text is left alone). With one,
  // adds the other live vehicles of the fleet as moving obstacles and lists them in
  // fleet.considered, rewriting *task_text. `now` is the fleet clock at receipt (UNIX time);
  // `start_time` overrides the plan's start (MPC: the request's time_s; NaN: the task's or now).
  // Returns an error message ("fleet.radius: ...") for a bad section, else empty.
  std::string prepare(std::string* task_text, double now, double start_time, FleetTag* tag,
                      std::vector<std::string>* considered);
  // Stores a vehicle's planned positions: times from its start (s) and positions (3 per time).
  void record(const FleetTag& tag, double horizon, const std::vector<double>& times,
              const std::vector<double>& positions, double now);
  // Positions of a plan's trajectory file text (its dense samples), for record().
  static bool positions_of_trajectory(const std::string& trajectory_json, std::vector<double>* times,
                                      std::vector<double>* positions, double* horizon);
  void forget(const FleetTag& tag);
  int live_plans(double now);

 private:
  struct Plan {
    double start = 0.0, horizon = 0.0, radius = 0.0;
    std::vector<double> t, p;  // p: 3 per time
  };
  void expire(double now);
  std::mutex mu_;
  std::map<std::string, std::map<std::string, Plan>> fleets_;  // fleet -> vehicle -> plan
};

// The fleet clock's "now": UNIX time, s.
double fleet_now();

}  // namespace qtraj::server
