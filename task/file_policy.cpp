// Confined and permissive reading of the files a task names; limits on JSON texts.
#include "task/file_policy.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <filesystem>
#include <set>

#include "task/task.hpp"

namespace qtraj {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

// The name as the request gave it, safe for a message and a log line.
std::string shown(const std::string& name) {
  std::string s;
  for (char c : name) s += (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) ? '?' : c;
  if (s.size() > 200) s = s.substr(0, 197) + "...";
  return "'" + s + "'";
}

bool inside(const fs::path& p, const fs::path& root) {
  auto a = root.begin(), b = p.begin();
  for (; a != root.end(); ++a, ++b) {
    if (a->empty() && std::next(a) == root.end()) break;  // "dir/" ends in an empty element
    if (b == p.end() || *a != *b) return false;
  }
  return true;
}

// Confined: the canonical form of every root (roots that do not exist are skipped).
std::vector<fs::path> canonical_roots(const FilePolicy& policy) {
  std::vector<fs::path> v;
  for (const auto& r : policy.roots) {
    std::error_code ec;
    const fs::path c = fs::canonical(r, ec);
    if (!ec && fs::is_directory(c, ec)) v.push_back(c);
  }
  return v;
}

struct Resolved {
  fs::path path;
  struct stat st{};
};

Resolved resolve(const FilePolicy& policy, const std::string& base_dir, const std::string& name,
                 const std::string& field, const char* what) {
  if (name.empty()) throw TaskError(field, "must not be empty");
  if (name.find('\0') != std::string::npos) throw TaskError(field, "must not contain NUL");
  const std::string kind = std::string(what) + " file";
  Resolved r;
  if (!policy.confined) {
    fs::path p(name);
    if (p.is_relative() && !base_dir.empty()) p = fs::path(base_dir) / p;
    std::error_code ec;
    r.path = fs::absolute(p, ec).lexically_normal();
    if (ec || ::stat(r.path.c_str(), &r.st) != 0)
      throw TaskError(field, "cannot read " + kind + " '" + p.string() + "'");
    if (!S_ISREG(r.st.st_mode))
      throw TaskError(field, "'" + p.string() + "' is not a regular file");
  } else {
    const std::vector<fs::path> roots = canonical_roots(policy);
    if (roots.empty())
      throw TaskError(field, "this server reads no files named by tasks (its operator sets task-dir)");
    fs::path p(name);
    if (p.is_relative()) p = (base_dir.empty() ? roots.front() : fs::path(base_dir)) / p;
    // One answer for everything outside, whether it exists or not.
    const std::string outside = shown(name) + " is not inside the folders this server reads " + kind +
                                "s from (its task-dir); name a file relative to it";
    // Inside both as written (so that no lookup outside the folders happens at all, and none can
    // serve as an oracle) and once symlinks are resolved.
    const fs::path lexical = p.lexically_normal();
    bool ok = false;
    for (const auto& root : roots) ok = ok || inside(lexical, root);
    for (const auto& root : policy.roots) ok = ok || inside(lexical, fs::path(root).lexically_normal());
    if (!ok) throw TaskError(field, outside);
    std::error_code ec;
    r.path = fs::weakly_canonical(p, ec);
    if (ec) throw TaskError(field, outside);
    ok = false;
    for (const auto& root : roots) ok = ok || inside(r.path, root);
    if (!ok) throw TaskError(field, outside);
    if (::lstat(r.path.c_str(), &r.st) != 0)
      throw TaskError(field, "no " + kind + " " + shown(name) + " in the server's task folder");
    if (!S_ISREG(r.st.st_mode)) throw TaskError(field, shown(name) + " is not a regular file");
  }
  if (static_cast<std::uintmax_t>(r.st.st_size) > policy.max_file_bytes)
    throw TaskError(field, shown(name) + " is larger than the limit of " +
                               std::to_string(policy.max_file_bytes) + " bytes");
  return r;
}

// Opens without blocking (a FIFO swapped in cannot hang us) and checks that the file opened is
// the one resolved (and, confined, still inside a root). Returns the descriptor.
int open_checked(const FilePolicy& policy, const Resolved& r, const std::string& name,
                 const std::string& field, const char* what) {
  int flags = O_RDONLY | O_NONBLOCK | O_CLOEXEC | O_NOCTTY;
  if (policy.confined) flags |= O_NOFOLLOW;  // the canonical path has no symlink left
  const int fd = ::open(r.path.c_str(), flags);
  if (fd < 0)
    throw TaskError(field, "cannot read " + std::string(what) + " file " +
                               (policy.confined ? shown(name) : "'" + r.path.string() + "'"));
  struct stat st{};
  bool same = ::fstat(fd, &st) == 0 && S_ISREG(st.st_mode) && st.st_dev == r.st.st_dev &&
              st.st_ino == r.st.st_ino;
  if (same && policy.confined) {
    char buf[4096];
    const std::string link = "/proc/self/fd/" + std::to_string(fd);
    const ssize_t n = ::readlink(link.c_str(), buf, sizeof buf - 1);
    if (n > 0) {
      const fs::path opened(std::string(buf, static_cast<size_t>(n)));
      bool ok = false;
      for (const auto& root : canonical_roots(policy)) ok = ok || inside(opened, root);
      same = ok;
    }
  }
  if (!same) {
    ::close(fd);
    throw TaskError(field, shown(name) + " changed while it was opened; not read");
  }
  return fd;
}

}  // namespace

std::string resolve_task_file(const FilePolicy& policy, const std::string& base_dir,
                              const std::string& name, const std::string& field, const char* what) {
  const Resolved r = resolve(policy, base_dir, name, field, what);
  ::close(open_checked(policy, r, name, field, what));  // readable, and no FIFO in disguise
  return r.path.string();
}

std::string read_task_file(const FilePolicy& policy, const std::string& base_dir,
                           const std::string& name, const std::string& field, const char* what) {
  const Resolved r = resolve(policy, base_dir, name, field, what);
  const int fd = open_checked(policy, r, name, field, what);
  std::string text;
  char buf[65536];
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      ::close(fd);
      throw TaskError(field, "cannot read " + std::string(what) + " file " + shown(name));
    }
    if (n == 0) break;
    text.append(buf, static_cast<size_t>(n));
    if (text.size() > policy.max_file_bytes) {  // it grew since it was checked
      ::close(fd);
      throw TaskError(field, shown(name) + " is larger than the limit of " +
                                 std::to_string(policy.max_file_bytes) + " bytes");
    }
  }
  ::close(fd);
  return text;
}

json parse_json_limited(const std::string& text, const std::string& field, bool quote_input) {
  if (text.size() > kMaxJsonBytes)
    throw TaskError(field, "the JSON text has " + std::to_string(text.size()) +
                               " bytes, more than the limit of " + std::to_string(kMaxJsonBytes));
  // Depth is checked as the parser goes (its own loop is iterative, but copying, printing and
  // walking a deep value are not): beyond kMaxJsonDepth the parse stops.
  std::vector<std::set<std::string>> keys;
  json::parser_callback_t cb = [&](int depth, json::parse_event_t event, json& parsed) {
    if ((event == json::parse_event_t::object_start || event == json::parse_event_t::array_start) &&
        depth >= kMaxJsonDepth)
      throw TaskError(field, "arrays and objects nested deeper than " + std::to_string(kMaxJsonDepth) +
                                 " levels");
    if (event == json::parse_event_t::object_start) {
      keys.emplace_back();
    } else if (event == json::parse_event_t::object_end) {
      if (!keys.empty()) keys.pop_back();
    } else if (event == json::parse_event_t::key && !keys.empty()) {
      const std::string k = parsed.get<std::string>();
      if (!keys.back().insert(k).second)
        throw TaskError(field, quote_input ? "duplicate key \"" + k + "\"" : std::string("duplicate key"));
    }
    return true;
  };
  try {
    return json::parse(text, cb);
  } catch (const json::parse_error& e) {
    if (!quote_input)
      throw TaskError(field, "not valid JSON (syntax error at byte " + std::to_string(e.byte) + ")");
    std::string m = e.what();
    const auto p = m.find("] ");
    if (m.rfind("[json.exception", 0) == 0 && p != std::string::npos) m = m.substr(p + 2);
    throw TaskError(field, m);
  } catch (const json::exception& e) {
    throw TaskError(field, quote_input ? std::string(e.what()) : std::string("not valid JSON"));
  }
}

}  // namespace qtraj
