// Obstacles hold along the whole path, not only at the nodes (PathSafetyOptions, solve()).
// Every figure asserted here is measured by this file's own dense sampler: the reference
// integrator (ARKODE Verner, not the solver's RK4) at its own tolerance, sampled at 2 kHz on a
// grid of its own, with the exact distance to each sphere |p - c(t)| - r (the solver's check
// reports a bound in quadratic-form units converted to metres; this one does not share it).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>

#include "solver/model_registry.hpp"
#include "solver/reference_integrator.hpp"
#include "solver/solve.hpp"
#include "solver/trajectory_check.hpp"
#include "task/task.hpp"
#include "task/trajectory_io.hpp"

using namespace qtraj;

namespace {

Task load(const char* name) {
  return load_task_file(std::string(QTRAJ_SOURCE_DIR) + "/tests/tasks/" + name);
}

struct Dense {
  double min_distance = kInf;  // m, smallest |p - c(t)| - r over obstacles and samples
  double worst_time = 0.0;
  double max_defect = 0.0;     // |x_ref(t_j+1) - x_j+1|_inf / max(1, |x_j+1|_inf)
};

// Spheres only (A = I / r^2): r from A(0, 0).
Dense sample_dense(const OcpProblem& p, const Solution& s, double rate = 2000.0) {
  Dense d;
  const ModelInfo* m = find_model(p.model);
  EXPECT_NE(m, nullptr);
  ReferenceSimulator sim(*m, s.model_parameters, 1e-10, 1e-10);
  const int J = p.intervals;
  const double T = s.horizon;
  for (int j = 0; j < J; ++j) {
    const double t0 = T * j / J, t1 = T * (j + 1) / J;
    std::vector<double> ts;
    for (double t = std::ceil(t0 * rate) / rate; t < t1; t += 1.0 / rate) ts.push_back(std::max(t, t0));
    ts.push_back(t1);
    Eigen::MatrixXd xs;
    Eigen::VectorXd x_end;
    EXPECT_TRUE(sim.simulate(s.x.row(j).transpose(), s.u.row(j).transpose(), t0, t1, ts, &xs, &x_end))
        << sim.message();
    const Eigen::VectorXd next = s.x.row(j + 1).transpose();
    d.max_defect = std::max(d.max_defect, (x_end - next).cwiseAbs().maxCoeff() / std::max(1.0, next.cwiseAbs().maxCoeff()));
    for (int i = 0; i < xs.rows(); ++i)
      for (const auto& o : p.obstacles) {
        const double r = 1.0 / std::sqrt(o.A(0, 0));
        const double dist = (xs.row(i).head<3>().transpose() - o.center_at(ts[i])).norm() - r;
        if (dist < d.min_distance) {
          d.min_distance = dist;
          d.worst_time = ts[i];
        }
      }
  }
  return d;
}

void print(const char* what, const Solution& s, const Dense& d) {
  std::printf("[ path     ] %-34s %-11s iter %4d  %.3f s  rounds %d  dense distance %+.3e m (t = %.3f s)  defect %.1e\n",
              what, to_string(s.status), s.iterations, s.solve_time_s, s.path.refinement_rounds,
              d.min_distance, d.worst_time, d.max_defect);
}

}  // namespace

// The node-only answer cuts the spheres between nodes; the check says so (it is what qtraj
// answered OK before this refinement existed).
TEST(PathSafety, NodeOnlyConstraintsCutCorners) {
  Task t = load("corner_cut_12m.json");
  t.problem.path_safety.enabled = false;
  const Solution s = solve(t.problem);
  ASSERT_TRUE(is_success(s.status)) << s.message;
  const Dense d = sample_dense(t.problem, s);
  print("node-only", s, d);
  const CheckReport c = check_solution(t.problem, s);
  EXPECT_GT(c.min_obstacle_margin, -1e-7);  // the nodes are clear...
  EXPECT_LT(d.min_distance, -1e-3);         // ...the path between them is not
}

// With the refinement (the default), the same task is OK and clear on every 2 kHz sample, with
// both NLP methods.
TEST(PathSafety, RefinementClearsTheDensePathSqp) {
  Task t = load("corner_cut_12m.json");
  const Solution s = solve(t.problem);
  const Dense d = sample_dense(t.problem, s);
  print("refined, sqp", s, d);
  ASSERT_EQ(s.status, SolveStatus::kOk) << s.message;
  EXPECT_GE(s.path.refinement_rounds, 1);
  EXPECT_GE(d.min_distance, -1e-6);
  EXPECT_LE(d.max_defect, t.problem.path_safety.accuracy * 1.01);
  EXPECT_TRUE(s.path.safe);
  EXPECT_GE(s.path.min_margin_dense_m, -1e-6);
  // The trajectory file carries the check's figures.
  const nlohmann::json j = trajectory_to_json(t, s);
  ASSERT_TRUE(j.contains("check"));
  EXPECT_TRUE(j["check"]["safe"].get<bool>());
  EXPECT_EQ(j["check"]["obstacles"].size(), 2u);
  EXPECT_NEAR(j["check"]["min_obstacle_margin_dense_m"].get<double>(), s.path.min_margin_dense_m, 1e-12);
  EXPECT_GE(j["check"]["refinement_rounds"].get<int>(), 1);
}

TEST(PathSafety, RefinementClearsTheDensePathIpopt) {
  Task t = load("corner_cut_12m.json");
  t.problem.solver.method = NlpMethod::kIpopt;
  t.problem.solver.hessian = HessianApproximation::kExact;
  t.problem.relaxation.enabled = true;  // the straight guess goes through both spheres
  const Solution s = solve(t.problem);
  const Dense d = sample_dense(t.problem, s);
  print("refined, ipopt", s, d);
  ASSERT_EQ(s.status, SolveStatus::kOk) << s.message;
  EXPECT_GE(d.min_distance, -1e-6);
}

// Without rounds left the cut path is never answered OK: UNSAFE_PATH, and the message says
// which obstacle and when.
TEST(PathSafety, UnrefinedCutIsUnsafePath) {
  Task t = load("corner_cut_12m.json");
  t.problem.path_safety.max_rounds = 0;
  const Solution s = solve(t.problem);
  const Dense d = sample_dense(t.problem, s);
  print("no rounds", s, d);
  EXPECT_EQ(s.status, SolveStatus::kUnsafePath) << s.message;
  EXPECT_NE(s.message.find("obstacle"), std::string::npos) << s.message;
  EXPECT_LT(d.min_distance, -1e-3);
  EXPECT_FALSE(is_success(s.status));
  const nlohmann::json j = trajectory_to_json(t, s);
  EXPECT_FALSE(j["check"]["safe"].get<bool>());
  EXPECT_EQ(j["solver"]["status"].get<std::string>(), "UNSAFE_PATH");
}

// A ball crossing the straight path at mid-flight: held along the path at its moving centre.
TEST(PathSafety, MovingObstacleIsAvoided) {
  Task t = load("moving_ball_12m.json");
  ASSERT_TRUE(t.problem.obstacles[0].moving());
  t.problem.solver.method = NlpMethod::kIpopt;
  t.problem.solver.hessian = HessianApproximation::kExact;
  t.problem.relaxation.enabled = true;
  const Solution s = solve(t.problem);
  const Dense d = sample_dense(t.problem, s);
  print("moving ball", s, d);
  ASSERT_EQ(s.status, SolveStatus::kOk) << s.message;
  EXPECT_GE(d.min_distance, -1e-6);
  // The straight flight would have hit it: the ball is at the line's middle at mid-time.
  const Eigen::Vector3d mid(6.0, 0.0, 0.0);
  EXPECT_LT((mid - t.problem.obstacles[0].center_at(3.0)).norm(), 0.8);
}

// A task that asks for more accuracy than its RK4 steps give: the refinement doubles the steps
// of the intervals whose re-integration defect exceeds it, before it answers OK.
TEST(PathSafety, AccuracyRefinesTheIntegration) {
  Task t = load_task_file(std::string(QTRAJ_SOURCE_DIR) + "/examples/paper/quadrotor_horizontal_10m.json");
  t.problem.integrator.substeps = 1;
  t.problem.path_safety.accuracy = 1e-7;
  const Solution s = solve(t.problem);
  const Dense d = sample_dense(t.problem, s);
  print("accuracy 1e-7", s, d);
  ASSERT_EQ(s.status, SolveStatus::kOk) << s.message;
  EXPECT_LE(d.max_defect, 1.05e-7);
  ASSERT_EQ(static_cast<int>(s.interval_substeps.size()), t.problem.intervals);
  int refined = 0;
  for (int m : s.interval_substeps) refined += m > 1;
  EXPECT_GT(refined, 0);
  // The same task at the default accuracy is left alone at one step: its defect is larger.
  Task loose = load_task_file(std::string(QTRAJ_SOURCE_DIR) + "/examples/paper/quadrotor_horizontal_10m.json");
  loose.problem.integrator.substeps = 1;
  loose.problem.path_safety.enabled = false;
  const Solution l = solve(loose.problem);
  EXPECT_GT(sample_dense(loose.problem, l).max_defect, 1e-7);
}

// Bad path-safety settings and moving obstacles are refused with the field named.
TEST(PathSafety, TaskFormatChecks) {
  auto parse_error = [](const std::string& text) {
    try {
      parse_task(nlohmann::json::parse(text), ".");
    } catch (const TaskError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  const std::string head =
      R"({"model": "quadrotor", "horizon": {"T": 4, "intervals": 10},
          "initial_state": {"base": "hover", "position": [0, 0, 0]},
          "terminal_state": {"base": "hover", "position": [2, 0, 0]}, )";
  EXPECT_NE(parse_error(head + R"("path_safety": {"rate": -1}})").find("path_safety.rate"), std::string::npos);
  EXPECT_NE(parse_error(head + R"("path_safety": {"tolerance": 3}})").find("path_safety.tolerance"), std::string::npos);
  EXPECT_NE(parse_error(head + R"("path_safety": {"bogus": 1}})").find("bogus"), std::string::npos);
  EXPECT_NE(parse_error(head + R"("obstacles": [{"radius": 1, "path": {"t": [0, 0], "center": [[0,0,0],[1,1,1]]}}]})")
                .find("obstacles[0].path.t[1]"),
            std::string::npos);
  EXPECT_NE(parse_error(head + R"("obstacles": [{"radius": 1, "center": [0, 0, 0], "path": {"t": [0], "center": [[0,0,0]]}}]})")
                .find("obstacles[0]"),
            std::string::npos);
  EXPECT_EQ(parse_error(head + R"("obstacles": [{"radius": 1, "path": {"t": [0, 2], "center": [[1,5,0],[1,6,0]]}}]})"), "");
  const Task ok = parse_task(nlohmann::json::parse(
      head + R"("obstacles": [{"radius": 1, "path": {"t": [0, 2], "center": [[1,5,0],[1,7,0]]}}]})"), ".");
  EXPECT_NEAR((ok.problem.obstacles[0].center_at(1.0) - Eigen::Vector3d(1, 6, 0)).norm(), 0.0, 1e-12);
  EXPECT_NEAR((ok.problem.obstacles[0].center_at(5.0) - Eigen::Vector3d(1, 7, 0)).norm(), 0.0, 1e-12);
}

// SQP elastic mode: a sphere almost centred on the straight guess puts the middle nodes deep
// inside it, where the linearised obstacle rows cannot be met by any step; the QP relaxes them
// with l1 slacks instead of stopping, and the SQP ends where Ipopt with the paper's relaxation
// does: OK and clear of the sphere on the dense path.
TEST(PathSafety, SqpElasticModeFromAGuessInsideAnObstacle) {
  Task t = load_task_file(std::string(QTRAJ_SOURCE_DIR) + "/examples/paper/quadrotor_horizontal_10m.json");
  Ellipsoid ball;
  ball.center = Eigen::Vector3d(5.0, 0.0, 0.0);  // node 10 of the straight guess: no gradient there
  ball.A = Eigen::Matrix3d::Identity() / (1.5 * 1.5);
  t.problem.obstacles = {ball};
  Task ti = t;
  const Solution s = solve(t.problem);
  const Dense d = sample_dense(t.problem, s);
  print("sqp, guess inside", s, d);
  ASSERT_EQ(s.status, SolveStatus::kOk) << s.message;
  EXPECT_NE(s.message.find("elastic mode"), std::string::npos) << s.message;
  EXPECT_GE(d.min_distance, -1e-6);
  ti.problem.solver.method = NlpMethod::kIpopt;
  ti.problem.solver.hessian = HessianApproximation::kExact;
  ti.problem.relaxation.enabled = true;
  const Solution si = solve(ti.problem);
  const Dense di = sample_dense(ti.problem, si);
  print("ipopt + relaxation, same guess", si, di);
  ASSERT_EQ(si.status, SolveStatus::kOk) << si.message;
  EXPECT_GE(di.min_distance, -1e-6);
}

// Per-interval RK4 steps all equal to the uniform count give the same discrete map, so the same
// solution (the refinement's integrator is the solver's, only finer where it must be).
TEST(PathSafety, UniformIntervalSubstepsAreTheUniformMap) {
  Task a = load_task_file(std::string(QTRAJ_SOURCE_DIR) + "/examples/paper/quadrotor_horizontal_10m.json");
  a.problem.path_safety.enabled = false;
  Task b = a;
  b.problem.integrator.interval_substeps.assign(b.problem.intervals, b.problem.integrator.substeps);
  const Solution sa = solve(a.problem), sb = solve(b.problem);
  ASSERT_EQ(sa.status, SolveStatus::kOk) << sa.message;
  ASSERT_EQ(sb.status, SolveStatus::kOk) << sb.message;
  EXPECT_EQ(sa.iterations, sb.iterations);
  EXPECT_NEAR(sa.objective, sb.objective, 1e-9 * std::abs(sa.objective));
  EXPECT_LT((sa.x - sb.x).cwiseAbs().maxCoeff(), 1e-7);
}

// The path check's 1 kHz samples come from the reference integrator's dense output (cubic
// Hermite on steps of at most 10 ms, ReferenceSimulator::set_dense_output) instead of a stop at
// every sample. On the most aggressive examples (the flip, the pendulum swing-up and the arm's
// reach) both ways give the same samples to far below the check's 1e-6 m, and the same x(t1).
TEST(PathSafety, DenseOutputSamplesMatchTheStoppedIntegration) {
  for (const char* name : {"quadrotor_flip.json", "pendulum_swing_up.json", "manipulator_reach_5m.json"}) {
    const Task task = load_task_file(std::string(QTRAJ_SOURCE_DIR) + "/examples/paper/" + name);
    const OcpProblem& p = task.problem;
    const Solution s = solve(p);
    ASSERT_TRUE(is_success(s.status)) << name << ": " << s.message;
    const auto model = model_for(p);
    ASSERT_NE(model, nullptr);
    ReferenceSimulator stopped(*model, s.model_parameters), dense(*model, s.model_parameters);
    dense.set_dense_output(true);
    const int J = p.intervals;
    double worst = 0.0, worst_end = 0.0;
    long steps_stopped = 0, steps_dense = 0;
    for (int j = 0; j < J; ++j) {
      const double t0 = s.horizon * j / J, t1 = s.horizon * (j + 1) / J;
      const int n = std::max(1, static_cast<int>(std::ceil((t1 - t0) * 1000.0 - 1e-9)));
      std::vector<double> times;
      for (int i = 0; i <= n; ++i) times.push_back(i == n ? t1 : t0 + (t1 - t0) * i / n);
      Eigen::MatrixXd a, b;
      Eigen::VectorXd ea, eb;
      const Eigen::VectorXd x0 = s.x.row(j).transpose(), u = s.u.row(j).transpose();
      ASSERT_TRUE(stopped.simulate(x0, u, t0, t1, times, &a, &ea)) << stopped.message();
      steps_stopped += stopped.last_num_steps();
      ASSERT_TRUE(dense.simulate(x0, u, t0, t1, times, &b, &eb)) << dense.message();
      steps_dense += dense.last_num_steps();
      const double scale = std::max(1.0, a.cwiseAbs().maxCoeff());
      worst = std::max(worst, (a - b).cwiseAbs().maxCoeff() / scale);
      worst_end = std::max(worst_end, (ea - eb).cwiseAbs().maxCoeff() / scale);
    }
    std::printf("%s: 1 kHz samples, dense output vs stopped: largest difference %.2e (relative), x(t1) %.2e; "
                "%ld steps instead of %ld\n", name, worst, worst_end, steps_dense, steps_stopped);
    EXPECT_LT(worst, 1e-8) << name;
    EXPECT_LT(worst_end, 1e-8) << name;
    EXPECT_LE(steps_dense, steps_stopped) << name;  // never more steps (4-5x fewer on the gentler flights)
  }
}

// The path check starts each interval with the step its previous interval's error control would
// have taken next (ReferenceSimulator::simulate's first_step, next_step()) instead of ARKODE's
// estimate from scratch. On h10 and the flip, at the check's 1e-9: the same x(t1) as a start from
// the estimate to far below the check's promise, at least a fifth fewer steps, and the same
// answer for the same call (the simulator keeps no history).
TEST(PathSafety, EachIntervalStartsFromThePreviousIntervalsStepWithTheSameEndState) {
  for (const char* file : {"reference/h10.json", "paper/quadrotor_flip.json"}) {
    const Task task = load_task_file(std::string(QTRAJ_SOURCE_DIR) + "/examples/" + file);
    const Solution s = solve(task.problem);
    ASSERT_TRUE(is_success(s.status)) << file << ": " << s.message;
    const auto model = model_for(task.problem);
    ASSERT_NE(model, nullptr);
    ReferenceSimulator carried(*model, s.model_parameters, 1e-9, 1e-9), fresh(*model, s.model_parameters, 1e-9, 1e-9);
    const int J = task.problem.intervals;
    long steps_carried = 0, steps_fresh = 0;
    double worst = 0.0;
    Eigen::VectorXd a, b, again;
    for (int j = 0; j < J; ++j) {
      const double t0 = s.horizon * j / J, t1 = s.horizon * (j + 1) / J;
      const Eigen::VectorXd x0 = s.x.row(j).transpose(), u = s.u.row(j).transpose();
      const double first = carried.next_step();
      EXPECT_EQ(first > 0.0, j > 0);
      ASSERT_TRUE(carried.simulate(x0, u, t0, t1, {}, nullptr, &a, first)) << carried.message();
      steps_carried += carried.last_num_steps();
      ASSERT_TRUE(fresh.simulate(x0, u, t0, t1, {}, nullptr, &b)) << fresh.message();
      steps_fresh += fresh.last_num_steps();
      worst = std::max(worst, (a - b).cwiseAbs().maxCoeff() / std::max(1.0, b.cwiseAbs().maxCoeff()));
      ASSERT_TRUE(fresh.simulate(x0, u, t0, t1, {}, nullptr, &again)) << fresh.message();
      EXPECT_EQ(again, b) << file << " interval " << j;  // the same call, the same answer
    }
    std::printf("%s: first step carried over: %ld steps (from ARKODE's estimate: %ld), x(t1) differs by %.2e\n",
                file, steps_carried, steps_fresh, worst);
    EXPECT_LT(worst, 1e-7) << file;  // the check's promise is 1e-4 (its tolerance 1e-9)
    EXPECT_LT(steps_carried, 0.8 * steps_fresh) << file;
  }
}

// The path check's tolerance follows the accuracy the task promises (path_check_tolerance): 1e-9
// at the default 1e-4, tighter for a stricter promise. The defects it then reports agree with a
// re-integration at 1e-11 (check_solution, this test's own) to far below the promise, on a gentle
// flight and on the flip, and to 3 digits where the defect is 1e-8 or more.
TEST(PathSafety, TheCheckTolerancesFollowTheAccuracyAndItsDefectsMatchATightReintegration) {
  EXPECT_DOUBLE_EQ(path_check_tolerance(1e-4), 1e-9);
  EXPECT_DOUBLE_EQ(path_check_tolerance(1.0), 1e-9);
  EXPECT_DOUBLE_EQ(path_check_tolerance(1e-7), 1e-10);
  EXPECT_DOUBLE_EQ(path_check_tolerance(1e-20), 1e-12);
  for (const char* name : {"quadrotor_horizontal_10m.json", "quadrotor_flip.json"}) {
    Task t = load_task_file(std::string(QTRAJ_SOURCE_DIR) + "/examples/paper/" + name);
    t.problem.integrator.substeps = 1;  // a defect well above the rounding, to compare
    t.problem.path_safety.enabled = false;
    const Solution s = solve(t.problem);
    ASSERT_TRUE(is_success(s.status)) << name << ": " << s.message;
    const CheckReport tight = check_solution(t.problem, s, 1e-11, 1e-11);
    ASSERT_TRUE(tight.ok) << tight.message;
    for (double accuracy : {1e-4, 1e-7}) {
      OcpProblem p = t.problem;
      p.path_safety.accuracy = accuracy;
      const PathReport r = scan_path(p, s, p.path_safety.rate);
      ASSERT_TRUE(r.ok) << r.message;
      EXPECT_DOUBLE_EQ(r.rtol, path_check_tolerance(accuracy));
      const double diff = std::abs(r.max_continuity_defect - tight.max_continuity_error);
      std::printf("%s: accuracy %.0e, rtol %.0e: defect %.6e, at 1e-11 %.6e\n", name, accuracy, r.rtol,
                  r.max_continuity_defect, tight.max_continuity_error);
      EXPECT_GT(tight.max_continuity_error, 1e-8) << name;
      EXPECT_LT(diff, 1e-3 * tight.max_continuity_error) << name;
      EXPECT_LT(diff, 1e-2 * accuracy) << name;
    }
  }
}
