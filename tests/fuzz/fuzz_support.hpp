#pragma once
// What the fuzz targets share: the folder a task may read files from (a fresh temporary one,
// so that no input can make a target read any other file), the file policy of a server's
// worker confined to it, and the split of an input into a task text and a file it may name.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "solver/model_registry.hpp"
#include "task/file_policy.hpp"

namespace qtraj::fuzz {

// QTRAJ_FUZZ_VERBOSE set: the targets print what became of each input (corpus debugging).
inline bool verbose() {
  static const bool v = std::getenv("QTRAJ_FUZZ_VERBOSE") != nullptr;
  return v;
}

// The temporary folder of this process (created once, removed at exit).
inline const std::string& task_dir() {
  static const std::string dir = [] {
    char tmpl[] = "/tmp/qtraj-fuzz-XXXXXX";
    const char* d = ::mkdtemp(tmpl);
    if (!d) {
      std::perror("qtraj fuzz: mkdtemp");
      std::abort();
    }
    std::string s = d;
    // arm.urdf: the repository's UR5 through a symlink, which the confined policy follows into
    // models/urdf (a root of the worker's policy), so that model_options.urdf can be reached.
    std::error_code ec;
    std::filesystem::create_symlink(repository_dir() + "/models/urdf/ur5.urdf", s + "/arm.urdf", ec);
    static std::string removed;
    removed = s;
    std::atexit([] {
      std::error_code ec;
      std::filesystem::remove_all(removed, ec);
    });
    return s;
  }();
  return dir;
}

// The policy of a server whose task-dir is task_dir(), as the pool sends it in a job header.
inline FilePolicy server_policy() { return FilePolicy::confined_to({task_dir()}, 1u << 20); }
// The worker's policy for a job (server/worker_main.cpp files_of): the header's, read back, and
// the repository's URDF folder.
inline FilePolicy worker_policy(const nlohmann::json& files = to_json(server_policy())) {
  FilePolicy p = file_policy_from_json(nlohmann::json::parse(files.dump()));
  if (p.confined) p.roots.push_back(repository_dir() + "/models/urdf");
  return p;
}

// An input is a task text, optionally followed by kFileSeparator and the content of the file
// task_dir()/guess.json (an initial guess). Without it that file does not exist. Returns the
// task text. (task_dir()/arm.urdf is always there, the repository's UR5.)
inline constexpr const char* kFileSeparator = "\n#qtraj-file\n";
inline std::string split_input(const uint8_t* data, size_t size) {
  const std::string input(reinterpret_cast<const char*>(data), size);
  const std::string file = task_dir() + "/guess.json";
  const size_t at = input.find(kFileSeparator);
  if (at == std::string::npos) {
    std::remove(file.c_str());
    return input;
  }
  {
    std::ofstream f(file, std::ios::binary | std::ios::trunc);
    f << input.substr(at + std::char_traits<char>::length(kFileSeparator));
  }
  return input.substr(0, at);
}

}  // namespace qtraj::fuzz
