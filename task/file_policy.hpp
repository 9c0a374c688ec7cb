#pragma once
// Which files a task may name (initial_guess.path, model_options.urdf) and how qtraj reads them,
// and the limits on every JSON text it parses (docs/task-format.md, "Files and limits").
//
// Two policies. Permissive (`qtraj solve`, the user's own files): any file the process can read;
// relative names start from the task's directory. Confined (the server's workers): only files
// that lie inside one of `roots` once symlinks and `..` are resolved; anything else is refused
// with one message that does not tell whether the file exists. Both read regular files only (no
// FIFOs, devices, /proc entries that are not files), opened non-blocking so that nothing can
// hang the reader, and at most `max_file_bytes`, checked before reading. No error message quotes
// the content of a file.
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace qtraj {

inline constexpr std::uintmax_t kDefaultMaxFileBytes = 16u << 20;  // a task's file, 16 MiB
inline constexpr int kMaxJsonDepth = 64;                            // nesting of arrays and objects
inline constexpr std::size_t kMaxJsonBytes = 64u << 20;             // any JSON text qtraj parses

struct FilePolicy {
  bool confined = false;
  std::vector<std::string> roots;  // confined: the folders files may lie in (absolute)
  std::uintmax_t max_file_bytes = kDefaultMaxFileBytes;

  static FilePolicy permissive() { return {}; }
  static FilePolicy confined_to(std::vector<std::string> roots,
                                std::uintmax_t max_file_bytes = kDefaultMaxFileBytes) {
    FilePolicy p;
    p.confined = true;
    p.roots = std::move(roots);
    p.max_file_bytes = max_file_bytes;
    return p;
  }
};

// The policy as the server sends it to a worker, and back (the job header). Inline: the server
// itself does not link the task library. Missing or malformed: confined to no folder at all.
inline nlohmann::json to_json(const FilePolicy& p) {
  return {{"confined", p.confined}, {"roots", p.roots}, {"max_file_bytes", p.max_file_bytes}};
}
inline FilePolicy file_policy_from_json(const nlohmann::json& j) {
  FilePolicy p = FilePolicy::confined_to({});
  if (!j.is_object()) return p;
  try {
    p.confined = j.value("confined", true);
    if (j.contains("roots")) p.roots = j.at("roots").get<std::vector<std::string>>();
    p.max_file_bytes = j.value("max_file_bytes", kDefaultMaxFileBytes);
  } catch (const nlohmann::json::exception&) {
    return FilePolicy::confined_to({});
  }
  return p;
}

// The file a task names: `name` as the task gives it, relative names against base_dir (a
// confined policy with an empty base_dir uses its first root). Checks everything but the
// content; returns the path to open (canonical when confined). Throws TaskError(field, ...).
// `what` names the kind of file in messages ("trajectory", "URDF").
std::string resolve_task_file(const FilePolicy& policy, const std::string& base_dir,
                              const std::string& name, const std::string& field, const char* what);
// Resolves as above and reads the whole file (non-blocking open, regular file, size cap).
std::string read_task_file(const FilePolicy& policy, const std::string& base_dir,
                           const std::string& name, const std::string& field, const char* what);

// Parses JSON text with the limits above (size, depth) and rejects duplicate keys. Errors are
// TaskErrors with `field`; with quote_input false the message never quotes the text (the file
// of someone else), only the byte offset.
nlohmann::json parse_json_limited(const std::string& text, const std::string& field,
                                  bool quote_input = true);

}  // namespace qtraj
