#pragma once
// Shared by the `qtraj` subcommands: each lives in its own cli_<name>.cpp and registers itself
// on the App with add_<name>_command(app, exit_code); the command's callback sets exit_code.
//
// Exit codes of every subcommand:
//   0  solved (OK or ACCEPTABLE)
//   1  solved with another status (infeasible, iteration or time limit, solver failure, ...)
//   2  the task or the command line is invalid
//   3  I/O or internal error (e.g. the output file cannot be written)
#include <CLI/CLI.hpp>

namespace qtraj::cli {

enum ExitCode : int { kExitOk = 0, kExitNotSolved = 1, kExitInvalid = 2, kExitError = 3 };

void add_solve_command(CLI::App& app, int& exit_code);

}  // namespace qtraj::cli
