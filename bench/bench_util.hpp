#pragma once
// Small helpers shared by the solver benchmarks: medians and the common command line.
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

namespace qtraj::bench {

inline double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// Takes `name VALUE` out of the command line into *value (the last one given wins) and returns
// the rest, the program's name first, for parse_args.
inline std::vector<char*> take_option(int argc, char** argv, const char* name, std::string* value) {
  std::vector<char*> rest{argv[0]};
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], name) && i + 1 < argc) *value = argv[++i];
    else rest.push_back(argv[i]);
  }
  return rest;
}

// Parses [--reps N] [--only SUBSTRING]; false (after printing the usage) on anything else.
inline bool parse_args(int argc, char** argv, const char* program, int* reps, std::string* only) {
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--reps") && i + 1 < argc) *reps = std::max(1, std::atoi(argv[++i]));
    else if (!std::strcmp(argv[i], "--only") && i + 1 < argc) *only = argv[++i];
    else {
      std::fprintf(stderr, "usage: %s [--reps N] [--only SUBSTRING]\n", program);
      return false;
    }
  }
  return true;
}

}  // namespace qtraj::bench
