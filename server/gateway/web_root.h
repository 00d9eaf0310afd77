// Where the gateway finds the browser viewer (web/index.html) when no --web DIR is given.
#pragma once

#include <string>

namespace holocap::server {

// `explicit_dir` when it is non-empty; else ./web, else the source tree's web/ (a build run from
// elsewhere); else "" (the viewer is not served, the stream still is).
std::string FindWebRoot(const std::string& explicit_dir);

}  // namespace holocap::server
