#include "common/log.h"

#include <spdlog/pattern_formatter.h>
#include <spdlog/sinks/stdout_color_sinks.h>

#include <chrono>
#include <ctime>
#include <mutex>

#include "trace/trace_context.h"

namespace deltavol::server {
namespace {

std::mutex g_mu;
spdlog::level::level_enum g_level = spdlog::level::info;
thread_local const LogFields* t_fields = nullptr;

constexpr char kTextPattern[] = "%Y-%m-%dT%H:%M:%S.%e %^%l%$ [%n] %v";

spdlog::sink_ptr Sink() {
  static spdlog::sink_ptr sink = [] {
    auto s = std::make_shared<spdlog::sinks::stderr_color_sink_mt>();
    s->set_pattern(kTextPattern);
    return s;
  }();
  return sink;
}

void AppendJsonString(std::string_view s, spdlog::memory_buf_t& out) {
  static constexpr char kHex[] = "0123456789abcdef";
  out.push_back('"');
  for (unsigned char c : s) {
    switch (c) {
      case '"':
        out.append(std::string_view("\\\""));
        break;
      case '\\':
        out.append(std::string_view("\\\\"));
        break;
      case '\n':
        out.append(std::string_view("\\n"));
        break;
      case '\r':
        out.append(std::string_view("\\r"));
        break;
      case '\t':
        out.append(std::string_view("\\t"));
        break;
      default:
        if (c < 0x20) {
          const char esc[6] = {'\\', 'u', '0', '0', kHex[c >> 4], kHex[c & 15]};
          out.append(esc, esc + 6);
        } else {
          out.push_back(static_cast<char>(c));
        }
    }
  }
  out.push_back('"');
}

void AppendField(std::string_view key, std::string_view value, spdlog::memory_buf_t& out) {
  out.append(std::string_view(", "));
  AppendJsonString(key, out);
  out.append(std::string_view(": "));
  AppendJsonString(value, out);
}

// One JSON object per line, UTC time with milliseconds; the thread's LogScope fields.
class JsonFormatter final : public spdlog::formatter {
 public:
  void format(const spdlog::details::log_msg& msg, spdlog::memory_buf_t& dest) override {
    const auto since = msg.time.time_since_epoch();
    const std::time_t secs = std::chrono::duration_cast<std::chrono::seconds>(since).count();
    const int ms = static_cast<int>(
        std::chrono::duration_cast<std::chrono::milliseconds>(since).count() % 1000);
    std::tm utc{};
    gmtime_r(&secs, &utc);
    char stamp[40];
    const size_t n = std::strftime(stamp, sizeof stamp, "%Y-%m-%dT%H:%M:%S", &utc);
    std::snprintf(stamp + n, sizeof stamp - n, ".%03dZ", ms);
    dest.append(std::string_view("{\"time\": "));
    AppendJsonString(stamp, dest);
    const auto level = spdlog::level::to_string_view(msg.level);
    AppendField("level", std::string_view(level.data(), level.size()), dest);
    AppendField("logger", std::string_view(msg.logger_name.data(), msg.logger_name.size()), dest);
    AppendField("message", std::string_view(msg.payload.data(), msg.payload.size()), dest);
    if (const LogFields* f = t_fields) {
      if (!f->job_id.empty()) AppendField("job_id", f->job_id, dest);
      if (!f->request_id.empty()) AppendField("request_id", f->request_id, dest);
      if (!f->traceparent.empty()) {
        AppendField("traceparent", f->traceparent, dest);
        const std::string trace_id = trace::TraceId(f->traceparent);
        if (!trace_id.empty()) AppendField("trace_id", trace_id, dest);
      }
    }
    dest.append(std::string_view("}\n"));
  }
  std::unique_ptr<spdlog::formatter> clone() const override {
    return std::make_unique<JsonFormatter>();
  }
};

}  // namespace

std::shared_ptr<spdlog::logger> Logger(const std::string& name) {
  std::lock_guard<std::mutex> lock(g_mu);
  if (auto existing = spdlog::get(name)) return existing;
  auto logger = std::make_shared<spdlog::logger>(name, Sink());
  logger->set_level(g_level);
  spdlog::register_logger(logger);
  return logger;
}

bool SetLogLevel(const std::string& level) {
  const auto parsed = spdlog::level::from_str(level);
  if (parsed == spdlog::level::off && level != "off") return false;
  std::lock_guard<std::mutex> lock(g_mu);
  g_level = parsed;
  spdlog::apply_all([&](const std::shared_ptr<spdlog::logger>& l) { l->set_level(parsed); });
  return true;
}

bool SetLogFormat(const std::string& format) {
  if (format == "json") {
    Sink()->set_formatter(std::make_unique<JsonFormatter>());
  } else if (format == "text") {
    Sink()->set_formatter(std::make_unique<spdlog::pattern_formatter>(kTextPattern));
  } else {
    return false;
  }
  return true;
}

LogScope::LogScope(LogFields fields) : previous_(t_fields), fields_(std::move(fields)) {
  t_fields = &fields_;
}

LogScope::~LogScope() { t_fields = previous_; }

}  // namespace deltavol::server
