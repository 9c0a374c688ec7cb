// qtraj: command-line front end. Each subcommand registers itself (see cli_common.hpp).
#include "client/cli_common.hpp"

#ifdef QTRAJ_WITH_DDS_CLI
namespace qtraj::cli {  // through a qtraj-server over DDS (client/cli_plan.cpp, cli_status.cpp, cli_mpc.cpp)
void add_plan_command(CLI::App& app, int& exit_code);
void add_status_command(CLI::App& app, int& exit_code);
void add_mpc_command(CLI::App& app, int& exit_code);
}  // namespace qtraj::cli
#endif

int main(int argc, char** argv) {
  CLI::App app{"qtraj: trajectory optimization for quadrotor-based robots"};
  app.require_subcommand(1);
  // Before the subcommands: they inherit fallthrough, so the option may also follow the
  // subcommand's name (qtraj status --cyclonedds-config FILE). Applied while parsing, before
  // any subcommand creates its DDS participant.
  app.fallthrough();
  app.add_option_function<std::string>("--cyclonedds-config", qtraj::cli::use_cyclonedds_config,
                                       "Cyclone DDS configuration file for plan, status and mpc "
                                       "(sets CYCLONEDDS_URI, as qtraj-server's option does)")
      ->trigger_on_parse();
  int exit_code = qtraj::cli::kExitOk;
  qtraj::cli::add_solve_command(app, exit_code);
  qtraj::cli::add_plot_command(app, exit_code);
#ifdef QTRAJ_WITH_DDS_CLI
  qtraj::cli::add_plan_command(app, exit_code);
  qtraj::cli::add_status_command(app, exit_code);
  qtraj::cli::add_mpc_command(app, exit_code);
#endif
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? qtraj::cli::kExitOk : qtraj::cli::kExitInvalid;
  }
  return exit_code;
}
