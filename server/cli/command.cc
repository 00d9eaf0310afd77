#include "server/cli/command.h"

#include <CLI/CLI.hpp>

namespace holocap::server {

bool Command::Selected() const { return subcommand_->parsed(); }

}  // namespace holocap::server
