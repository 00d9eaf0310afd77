#include "core/log.h"

#include <fmt/chrono.h>
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <spdlog/sinks/ansicolor_sink.h>
#include <spdlog/sinks/base_sink.h>
#include <spdlog/sinks/stdout_sinks.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <mutex>

namespace holocap {
namespace {

// One JSON object per line; the message is escaped by nlohmann-json.
class JsonLinesSink final : public spdlog::sinks::base_sink<std::mutex> {
 public:
  explicit JsonLinesSink(std::FILE* file) : file_(file) {}
  ~JsonLinesSink() override {
    if (file_) std::fclose(file_);
  }

 protected:
  void sink_it_(const spdlog::details::log_msg& msg) override {
    const auto since_epoch = msg.time.time_since_epoch();
    const double unix_s = std::chrono::duration<double>(since_epoch).count();
    nlohmann::json j = {
        {"time", unix_s},
        {"level", std::string(spdlog::level::to_string_view(msg.level).data(),
                              spdlog::level::to_string_view(msg.level).size())},
        {"logger", std::string(msg.logger_name.data(), msg.logger_name.size())},
        {"thread", msg.thread_id},
        {"msg", std::string(msg.payload.data(), msg.payload.size())},
    };
    const std::string line = j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) + "\n";
    std::fwrite(line.data(), 1, line.size(), file_);
  }
  void flush_() override { std::fflush(file_); }

 private:
  std::FILE* file_;
};

}  // namespace

Status InitLogging(const LogOptions& options) {
  const spdlog::level::level_enum level = spdlog::level::from_str(options.level);
  if (level == spdlog::level::off && options.level != "off")
    return InvalidArgumentError(fmt::format(
        "--log-level '{}': expected trace, debug, info, warn, error, critical or off", options.level));

  std::vector<spdlog::sink_ptr> sinks;
  const bool color = isatty(STDERR_FILENO) && std::getenv("NO_COLOR") == nullptr;
  spdlog::sink_ptr console;
  if (color) {
    console = std::make_shared<spdlog::sinks::ansicolor_stderr_sink_mt>();
  } else {
    console = std::make_shared<spdlog::sinks::stderr_sink_mt>();
  }
  console->set_pattern(color ? "%^%L%$ %H:%M:%S.%e %n] %v" : "%L %H:%M:%S.%e %n] %v");
  console->set_level(options.quiet ? spdlog::level::warn : level);
  sinks.push_back(console);

  if (!options.json_path.empty()) {
    std::FILE* f = std::fopen(options.json_path.c_str(), "a");
    if (!f) return NotFoundError(fmt::format("{}: cannot open the JSON log file for appending", options.json_path));
    auto json = std::make_shared<JsonLinesSink>(f);
    json->set_level(level);
    sinks.push_back(json);
  }
  auto logger = std::make_shared<spdlog::logger>("holocap", sinks.begin(), sinks.end());
  logger->set_level(level);
  logger->flush_on(spdlog::level::warn);
  spdlog::set_default_logger(logger);
  return OkStatus();
}

}  // namespace holocap
