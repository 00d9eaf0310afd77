// The `holocap` CLI's subcommand interface. Each subcommand binds its CLI11 options to its own
// members in Add*Command() and runs only when it was selected.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include "core/status.h"

namespace CLI {
class App;
}

namespace holocap::server {

struct GlobalOptions {
  std::string log_level = "info";
  std::string log_json;
  bool quiet = false;
  int device = -1;  // --device; -1: $HOLOCAP_DEVICE, else the first GPU, else device 0
};

class Command {
 public:
  explicit Command(CLI::App* subcommand) : subcommand_(subcommand) {}
  virtual ~Command() = default;
  // True when this subcommand was the one given on the command line.
  bool Selected() const;
  // Runtime failures return a Status (exit code 1); usage errors are CLI11's (exit code 2).
  virtual Status Run(const GlobalOptions& global) = 0;

 protected:
  CLI::App* subcommand_;
};

// Each adds its subcommand to `app` and returns the object that runs it.
std::unique_ptr<Command> AddAlignCommand(CLI::App& app);
std::unique_ptr<Command> AddCalibrateCommand(CLI::App& app);
std::unique_ptr<Command> AddCaptureCommand(CLI::App& app);
std::unique_ptr<Command> AddDevicesCommand(CLI::App& app);
std::unique_ptr<Command> AddEvalCommand(CLI::App& app);
std::unique_ptr<Command> AddExportCommand(CLI::App& app);
std::unique_ptr<Command> AddMergeCommand(CLI::App& app);
std::unique_ptr<Command> AddSequenceCommand(CLI::App& app);
std::unique_ptr<Command> AddSimulateCommand(CLI::App& app);
std::unique_ptr<Command> AddReconstructCommand(CLI::App& app);
std::unique_ptr<Command> AddScanCommand(CLI::App& app);
std::unique_ptr<Command> AddServeCommand(CLI::App& app);
std::unique_ptr<Command> AddTrainCommand(CLI::App& app);
// Processes (issue #8): the supervisor and its two roles.
std::unique_ptr<Command> AddSuperviseCommand(CLI::App& app);
std::unique_ptr<Command> AddGatewayCommand(CLI::App& app);
std::unique_ptr<Command> AddReconstructWorkerCommand(CLI::App& app);
std::unique_ptr<Command> AddCaptureWorkerCommand(CLI::App& app);  // the capture role (issue #9)

// Command-line values that override the serve config (supervise, serve --config).
struct SupervisorOverrides {
  std::optional<uint16_t> port;
  std::optional<std::string> token;
  std::optional<std::string> status_file;
};
// Loads the config, applies the overrides and runs the supervisor (supervise_command.cc).
Status RunSupervisorFromFile(const std::string& config_path, const SupervisorOverrides& overrides,
                             const GlobalOptions& global);

}  // namespace holocap::server
