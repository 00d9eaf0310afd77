// `holocap supervise --config configs/serve/demo.yaml [--port P] [--token T] [--status-file F]`:
// the supervisor (server/process/supervisor.h): creates the mesh ring, starts the reconstruct
// worker and the gateway, restarts them when they crash or hang, reports health, and talks to
// systemd (configs/systemd/holocap.service). `holocap serve --config FILE` runs the same.
#include <CLI/CLI.hpp>

#include "server/cli/command.h"
#include "server/process/supervisor.h"

namespace holocap::server {

Status RunSupervisorFromFile(const std::string& config_path, const SupervisorOverrides& overrides,
                             const GlobalOptions& global) {
  Result<SupervisorConfig> config = LoadSupervisorConfig(config_path);
  if (!config.ok()) return config.status().WithContext("--config");
  if (overrides.port) config->port = *overrides.port;
  if (overrides.token) config->token = *overrides.token;
  if (overrides.status_file) config->status_file = *overrides.status_file;
  return RunSupervisor(*config, global.log_level);
}

namespace {

class SuperviseCommand final : public Command {
 public:
  explicit SuperviseCommand(CLI::App& app)
      : Command(app.add_subcommand("supervise",
                                   "Run the live server as processes (reconstruct, gateway) under a supervisor")) {
    subcommand_->add_option("--config", config_, "Serve config (configs/serve/demo.yaml)")->required();
    subcommand_->add_option("--port", port_, "TCP port of the gateway (overrides gateway.port; 0: any free port)");
    subcommand_->add_option("--token", token_, "Stream token (overrides gateway.token and HOLOCAP_TOKEN)");
    subcommand_->add_option("--status-file", status_file_, "Health JSON file (overrides supervisor.status_file)");
  }

  Status Run(const GlobalOptions& global) override {
    SupervisorOverrides o;
    if (subcommand_->count("--port")) o.port = port_;
    if (subcommand_->count("--token")) o.token = token_;
    if (subcommand_->count("--status-file")) o.status_file = status_file_;
    return RunSupervisorFromFile(config_, o, global);
  }

 private:
  std::string config_;
  uint16_t port_ = 0;
  std::string token_, status_file_;
};

}  // namespace

std::unique_ptr<Command> AddSuperviseCommand(CLI::App& app) { return std::make_unique<SuperviseCommand>(app); }

}  // namespace holocap::server
