// The `holocap` binary: one CLI with subcommands (CLI11). Exit codes: 0 success, 1 runtime
// failure, 2 bad usage.
#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <malloc.h>

#include <cstdio>
#include <cstdlib>
#include <vector>

#include "core/log.h"
#include "server/cli/command.h"
#include "server/version.h"

namespace {

// Every subcommand works frame by frame: it allocates the same large buffers for each frame (a
// Draco encode of a 50k-triangle mesh allocates and frees a few MB of corner tables) and frees them
// again. glibc's default (a trim threshold that follows its dynamic mmap threshold, at most
// 64 MiB) returns the freed heap top to the kernel after each frame, so the next frame faults the
// same pages in again: about half of `serve --encode-live`'s 23 ms per encode (docs/benchmarks.md,
// "stream"). Keep up to 256 MiB of freed heap for reuse and serve
// allocations up to 32 MiB (glibc's largest setting) from the heap. The MALLOC_TRIM_THRESHOLD_ and
// MALLOC_MMAP_THRESHOLD_ environment variables still override this.
void KeepFreedHeapForReuse() {
  if (std::getenv("MALLOC_TRIM_THRESHOLD_") == nullptr) mallopt(M_TRIM_THRESHOLD, 256 << 20);
  if (std::getenv("MALLOC_MMAP_THRESHOLD_") == nullptr) mallopt(M_MMAP_THRESHOLD, 32 << 20);
}

}  // namespace

int main(int argc, char** argv) {
  using namespace holocap;
  KeepFreedHeapForReuse();
  CLI::App app{"holocap: live volumetric performance capture and offline reconstruction", "holocap"};
  app.set_version_flag("--version", std::string("holocap ") + server::kVersion);
  app.require_subcommand(0, 1);
  app.fallthrough();

  server::GlobalOptions global;
  app.add_option("--log-level", global.log_level, "trace, debug, info, warn, error, critical or off")
      ->capture_default_str();
  app.add_option("--log-json", global.log_json, "Also append JSON-lines logs to this file");
  app.add_flag("-q,--quiet", global.quiet, "Show only warnings and errors on stderr");
  app.add_option("--device", global.device, "OpenCL device index from `holocap devices` (env HOLOCAP_DEVICE)")
      ->check(CLI::NonNegativeNumber);

  std::vector<std::unique_ptr<server::Command>> commands;
  commands.push_back(server::AddDevicesCommand(app));
  commands.push_back(server::AddEvalCommand(app));
  commands.push_back(server::AddSequenceCommand(app));
  commands.push_back(server::AddSimulateCommand(app));
  commands.push_back(server::AddScanCommand(app));
  commands.push_back(server::AddAlignCommand(app));
  commands.push_back(server::AddCalibrateCommand(app));
  commands.push_back(server::AddCaptureCommand(app));
  commands.push_back(server::AddReconstructCommand(app));
  commands.push_back(server::AddExportCommand(app));
  commands.push_back(server::AddMergeCommand(app));
  commands.push_back(server::AddServeCommand(app));
  commands.push_back(server::AddTrainCommand(app));
  commands.push_back(server::AddSuperviseCommand(app));
  commands.push_back(server::AddGatewayCommand(app));
  commands.push_back(server::AddReconstructWorkerCommand(app));
  commands.push_back(server::AddCaptureWorkerCommand(app));

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ExtrasError& e) {
    if (app.get_subcommands().empty() && !app.remaining().empty() && app.remaining().front()[0] != '-') {
      std::fprintf(stderr, "holocap: error: unknown subcommand '%s' (see 'holocap --help' for the list)\n",
                   app.remaining().front().c_str());
    } else {
      std::fprintf(stderr, "holocap: error: %s (see 'holocap --help')\n", e.what());
    }
    return 2;
  } catch (const CLI::ParseError& e) {
    std::fprintf(stderr, "holocap: error: %s (see 'holocap --help')\n", e.what());
    return 2;
  }
  if (app.get_subcommands().empty()) {
    std::fprintf(stderr, "holocap: error: a subcommand is required (see 'holocap --help')\n");
    return 2;
  }

  if (Status s = InitLogging({.level = global.log_level, .json_path = global.log_json, .quiet = global.quiet});
      !s.ok()) {
    std::fprintf(stderr, "holocap: error: %s\n", s.message().c_str());
    return s.code() == StatusCode::kInvalidArgument ? 2 : 1;
  }
  for (auto& command : commands) {
    if (!command->Selected()) continue;
    const Status s = command->Run(global);
    if (!s.ok()) {
      spdlog::error("{}", s.ToString());
      spdlog::shutdown();
      return 1;
    }
    return 0;
  }
  return 2;
}
