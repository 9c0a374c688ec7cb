// The files a task may name (task/file_policy.hpp) and the limits on JSON: confined reading
// refuses everything outside its folders with one message that quotes nothing of the file, reads
// regular files only without ever blocking, and caps the size; deep JSON is an error, not a crash.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <iostream>

#include "task/file_policy.hpp"
#include "task/task.hpp"
#include "task/trajectory_io.hpp"

namespace qtraj {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

const std::string kSecret = "TOP-SECRET-CONTENT-4711";

// <tmp>/outside/secret.json (not allowed) and <tmp>/allowed/ (the root).
struct Folders {
  Folders() {
    char tmpl[] = "/tmp/qtraj_policy_XXXXXX";
    base = mkdtemp(tmpl);
    fs::create_directories(root());
    fs::create_directories(base + "/outside");
    std::ofstream(outside_file()) << "{\"format\": \"" << kSecret << "\"}";
  }
  ~Folders() {
    std::error_code ec;
    fs::remove_all(base, ec);
  }
  std::string root() const { return base + "/allowed"; }
  std::string outside_file() const { return base + "/outside/secret.json"; }
  std::string file(const std::string& name) const { return root() + "/" + name; }
  std::string base;
};

// The TaskError of reading `name`; fails the test when it was read.
TaskError refusal(const FilePolicy& p, const std::string& base_dir, const std::string& name) {
  try {
    read_task_file(p, base_dir, name, "initial_guess.path", "trajectory");
  } catch (const TaskError& e) {
    return e;
  }
  ADD_FAILURE() << name << " was read";
  return TaskError("", "");
}

int g_refused = 0;

void expect_refused(const FilePolicy& p, const std::string& base_dir, const std::string& name,
                    const std::string& why) {
  const TaskError e = refusal(p, base_dir, name);
  EXPECT_EQ(e.field, "initial_guess.path") << name;
  EXPECT_EQ(std::string(e.what()).rfind("initial_guess.path: ", 0), 0u) << e.what();
  EXPECT_NE(std::string(e.what()).find(why), std::string::npos) << name << ": " << e.what();
  EXPECT_EQ(std::string(e.what()).find(kSecret), std::string::npos) << e.what();
  EXPECT_EQ(std::string(e.what()).find("root:"), std::string::npos) << e.what();
  ++g_refused;
}

TEST(FilePolicy, ConfinedRefusesEverythingOutsideItsFolderAlike) {
  Folders f;
  const FilePolicy p = FilePolicy::confined_to({f.root()});
  const std::string outside = "is not inside the folders";
  g_refused = 0;
  expect_refused(p, f.root(), f.outside_file(), outside);            // absolute
  expect_refused(p, f.root(), "/etc/passwd", outside);                // absolute, a system file
  expect_refused(p, f.root(), "../outside/secret.json", outside);     // ..
  expect_refused(p, f.root(), "sub/../../outside/secret.json", outside);
  expect_refused(p, "/", "etc/passwd", outside);                      // base_dir "/" (a client's)
  fs::create_symlink(f.outside_file(), f.file("escape.json"));        // symlink out
  expect_refused(p, f.root(), "escape.json", outside);
  fs::create_directory_symlink(f.base + "/outside", f.file("outdir"));
  expect_refused(p, f.root(), "outdir/secret.json", outside);
  int pipefd[2];
  ASSERT_EQ(pipe(pipefd), 0);
  expect_refused(p, f.root(), "/proc/self/fd/" + std::to_string(pipefd[0]), outside);
  // Outside, "exists" and "does not exist" are one answer.
  const std::string a = refusal(p, f.root(), "../outside/secret.json").what();
  const std::string b = refusal(p, f.root(), "../outside/missing.json").what();
  EXPECT_EQ(a.substr(a.find("' ")), b.substr(b.find("' "))) << a << " | " << b;
  std::cout << "[ figures ] confined policy: " << g_refused << " outside names refused alike\n";
  close(pipefd[0]);
  close(pipefd[1]);
}

TEST(FilePolicy, ConfinedReadsRegularFilesOnlyWithinTheCapAndNeverBlocks) {
  Folders f;
  FilePolicy p = FilePolicy::confined_to({f.root()}, 4096);
  g_refused = 0;
  ASSERT_EQ(mkfifo(f.file("fifo.json").c_str(), 0600), 0);  // opened blocking, this would hang
  expect_refused(p, f.root(), "fifo.json", "is not a regular file");
  fs::create_directories(f.file("dir.json"));
  expect_refused(p, f.root(), "dir.json", "is not a regular file");
  std::ofstream(f.file("big.json")) << std::string(8192, ' ') << kSecret;
  expect_refused(p, f.root(), "big.json", "larger than the limit of 4096 bytes");
  expect_refused(p, f.root(), "missing.json", "no trajectory file");
  std::cout << "[ figures ] confined policy: " << g_refused << " non-regular, oversized or missing files refused\n";
  // Good files: relative, in a subfolder, through a symlink that stays inside.
  std::ofstream(f.file("good.json")) << "{\"ok\": 1}";
  fs::create_directories(f.file("sub"));
  std::ofstream(f.file("sub/deeper.json")) << "{\"ok\": 2}";
  fs::create_symlink(f.file("good.json"), f.file("alias.json"));
  EXPECT_EQ(read_task_file(p, f.root(), "good.json", "x", "trajectory"), "{\"ok\": 1}");
  EXPECT_EQ(read_task_file(p, f.root(), "sub/deeper.json", "x", "trajectory"), "{\"ok\": 2}");
  EXPECT_EQ(read_task_file(p, f.root(), "sub/../good.json", "x", "trajectory"), "{\"ok\": 1}");
  EXPECT_EQ(read_task_file(p, f.root(), "alias.json", "x", "trajectory"), "{\"ok\": 1}");
  EXPECT_EQ(read_task_file(p, "", "good.json", "x", "trajectory"), "{\"ok\": 1}");  // first root
  EXPECT_EQ(read_task_file(p, f.root(), f.file("good.json"), "x", "trajectory"), "{\"ok\": 1}");
  // No folder at all: nothing is read.
  const TaskError none = refusal(FilePolicy::confined_to({}), f.root(), "good.json");
  EXPECT_NE(std::string(none.what()).find("reads no files"), std::string::npos) << none.what();
}

TEST(FilePolicy, PermissiveReadsTheUsersFilesButNoFifoNorDevice) {
  Folders f;
  const FilePolicy p = FilePolicy::permissive();
  std::ofstream(f.file("good.json")) << "{}";
  EXPECT_EQ(read_task_file(p, f.root(), "good.json", "x", "trajectory"), "{}");
  EXPECT_NE(read_task_file(p, f.root(), "../outside/secret.json", "x", "trajectory").find(kSecret), std::string::npos);
  ASSERT_EQ(mkfifo(f.file("fifo.json").c_str(), 0600), 0);
  g_refused = 0;
  expect_refused(p, f.root(), "fifo.json", "is not a regular file");
  expect_refused(p, f.root(), "/dev/zero", "is not a regular file");
  int pipefd[2];
  ASSERT_EQ(pipe(pipefd), 0);
  expect_refused(p, f.root(), "/proc/self/fd/" + std::to_string(pipefd[0]), "is not a regular file");
  close(pipefd[0]);
  close(pipefd[1]);
  FilePolicy small = p;
  small.max_file_bytes = 10;
  expect_refused(small, f.root(), "../outside/secret.json", "larger than the limit");
  std::cout << "[ figures ] permissive policy: " << g_refused << " non-regular or oversized files refused\n";
}

json quick_task() {
  return json::parse(R"({"model": "quadrotor", "horizon": {"T": 2.0, "intervals": 10}})");
}

TEST(FilePolicy, TaskParserAppliesThePolicyToTheGuessAndTheUrdf) {
  Folders f;
  // A real trajectory file inside the root, and a copy outside.
  const Task t = parse_task(quick_task(), ".");
  Solution s;
  s.x = t.problem.guess.x;
  s.u = t.problem.guess.u;
  s.horizon = 2.0;
  write_json_file(f.file("guess.json"), trajectory_to_json(t, s));
  fs::copy_file(f.file("guess.json"), f.base + "/outside/guess.json");
  const FilePolicy p = FilePolicy::confined_to({f.root()});
  json task = quick_task();
  task["initial_guess"] = {{"type", "trajectory"}, {"path", "guess.json"}};
  EXPECT_NO_THROW(parse_task(task, f.root(), p));
  task["initial_guess"]["path"] = "../outside/guess.json";
  try {
    parse_task(task, f.root(), p);
    ADD_FAILURE() << "the outside guess was read";
  } catch (const TaskError& e) {
    EXPECT_EQ(e.field, "initial_guess.path") << e.what();
  }
  EXPECT_NO_THROW(parse_task(task, f.root()));  // the CLI's permissive default reads it
  // A file inside that is not a trajectory: the message names the field, quotes nothing.
  std::ofstream(f.file("junk.json")) << "{\"format\": \"" << kSecret << "\", \"model\": \"" << kSecret << "\"}";
  std::ofstream(f.file("notjson.json")) << kSecret << " {";
  for (const char* name : {"junk.json", "notjson.json"}) {
    task["initial_guess"]["path"] = name;
    try {
      parse_task(task, f.root(), p);
      ADD_FAILURE() << name << " was accepted";
    } catch (const TaskError& e) {
      EXPECT_EQ(e.field, "initial_guess.path") << e.what();
      EXPECT_EQ(std::string(e.what()).find(kSecret), std::string::npos) << e.what();
    }
  }
  // The URDF of a manipulator variant: outside refused on model_options.urdf.
  if (find_model("aerial_manipulator")) {
    json m = json::parse(R"({"model": "aerial_manipulator", "horizon": {"T": 2.0, "intervals": 4}})");
    m["model_options"] = {{"urdf", f.outside_file()}};
    try {
      parse_task(m, f.root(), p);
      ADD_FAILURE() << "the outside URDF was accepted";
    } catch (const TaskError& e) {
      EXPECT_EQ(e.field, "model_options.urdf") << e.what();
      EXPECT_NE(std::string(e.what()).find("is not inside the folders"), std::string::npos) << e.what();
    }
    // The repository's URDF folder, as the server's workers allow it, by absolute name.
    const std::string urdf_dir = repository_dir() + "/models/urdf";
    m["model_options"] = {{"urdf", urdf_dir + "/ur5.urdf"}};
    EXPECT_NO_THROW(parse_task(m, f.root(), FilePolicy::confined_to({f.root(), urdf_dir})));
  }
}

std::string nested(int depth) { return std::string(depth, '[') + std::string(depth, ']'); }

TEST(JsonLimits, DeepJsonIsAClearErrorNotAStackOverflow) {
  for (int depth : {65, 1000, 90000}) {
    try {
      parse_task_text("{\"model\": \"quadrotor\", \"description\": " + nested(depth) + "}", ".");
      ADD_FAILURE() << depth << " levels were accepted";
    } catch (const TaskError& e) {
      EXPECT_EQ(e.field, "<json>");
      EXPECT_NE(std::string(e.what()).find("nested deeper than 64"), std::string::npos) << e.what();
    }
  }
  // 64 levels are still JSON (the task then fails on the field, not on the parser).
  try {
    parse_task_text("{\"model\": \"quadrotor\", \"description\": " + nested(63) + "}", ".");
  } catch (const TaskError& e) {
    EXPECT_EQ(e.field, "description") << e.what();
  }
  // The same through a task file (qtraj solve) and a trajectory file named by a task.
  Folders f;
  std::ofstream(f.file("deep_task.json")) << nested(90000);
  try {
    load_task_file(f.file("deep_task.json"));
    ADD_FAILURE() << "the deep task file was accepted";
  } catch (const TaskError& e) {
    EXPECT_EQ(e.field, "<json>") << e.what();
  }
  std::ofstream(f.file("deep_guess.json")) << nested(90000);
  json task = quick_task();
  task["initial_guess"] = {{"type", "trajectory"}, {"path", "deep_guess.json"}};
  try {
    parse_task(task, f.root());
    ADD_FAILURE() << "the deep guess was accepted";
  } catch (const TaskError& e) {
    EXPECT_EQ(e.field, "initial_guess.path") << e.what();
    EXPECT_NE(std::string(e.what()).find("nested deeper"), std::string::npos) << e.what();
  }
  std::cout << "[ figures ] JSON nested 65, 1000 and 90000 deep: refused at depth " << kMaxJsonDepth << "\n";
}

TEST(OutputEstimate, BoundsTheTrajectoryFileFromAbove) {
  for (double rate : {10.0, 100.0, 1000.0}) {
    json task = quick_task();
    task["output"] = {{"sample_rate", rate}};
    const Task t = parse_task(task, ".");
    // Numbers with all their digits, as a solver's are (the guess has round ones).
    Solution s;
    s.x = t.problem.guess.x + 1e-3 * Eigen::MatrixXd::Random(t.problem.guess.x.rows(), t.problem.guess.x.cols());
    s.u = t.problem.guess.u + 1e-3 * Eigen::MatrixXd::Random(t.problem.guess.u.rows(), t.problem.guess.u.cols());
    s.horizon = 2.0;
    for (int j = 0; j < t.problem.intervals; ++j)  // feedback gains, as every solve returns them
      s.feedback_K.push_back(Eigen::MatrixXd::Random(t.model->nu, t.model->nx));
    const size_t actual = trajectory_to_json(t, s).dump().size();
    const size_t estimate = estimate_trajectory_bytes(t);
    std::cout << "[ figures ] sample_rate " << rate << " Hz: trajectory " << actual << " bytes, estimate "
              << estimate << " bytes\n";
    EXPECT_GE(estimate, actual);
    EXPECT_LE(estimate, 2 * actual + 20000);  // an estimate, not a refusal of everything
  }
}

}  // namespace
}  // namespace qtraj
