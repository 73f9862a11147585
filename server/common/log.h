// Named spdlog loggers of the daemon ("deltavold", "scheduler", "executor", "cas", "jobs"), all
// writing to one stderr sink with one pattern and level. Every line about a job names the job id
// first: "job j-0123456789abcdef: ...".
#pragma once

#include <memory>
#include <string>

#include <spdlog/spdlog.h>

namespace deltavol::server {

// The logger `name`, created on first use with the shared sink.
std::shared_ptr<spdlog::logger> Logger(const std::string& name);

// Sets the level of every daemon logger ("trace", "debug", "info", "warn", "error", "off").
// Returns false for an unknown level name.
bool SetLogLevel(const std::string& level);

}  // namespace deltavol::server
