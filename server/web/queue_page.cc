#include "web/queue_page.h"

#include <civetweb.h>
#include <google/protobuf/util/time_util.h>

#include <chrono>
#include <cstring>
#include <regex>
#include <string_view>

#include "common/log.h"
#include "queue/scheduler.h"
#include "storage/blob_store.h"
#include "web/queue_html.h"

namespace deltavol::server {

struct QueuePage::Impl {
  Scheduler* scheduler = nullptr;
  BlobStore* blobs = nullptr;
  std::string version;
  mg_context* ctx = nullptr;
  int port = 0;
};

namespace {

int64_t NowMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// Security headers of every response: nothing runs, nothing is fetched, no framing.
constexpr char kHeaders[] =
    "Cache-Control: no-store\r\n"
    "X-Content-Type-Options: nosniff\r\n"
    "X-Frame-Options: DENY\r\n"
    "Referrer-Policy: no-referrer\r\n"
    "Content-Security-Policy: default-src 'none'; style-src 'unsafe-inline'; img-src data:\r\n"
    "Connection: close\r\n";

int Send(mg_connection* conn, int code, const char* type, std::string_view body,
         const std::string& extra = "") {
  const char* reason = code == 200   ? "OK"
                       : code == 400 ? "Bad Request"
                       : code == 404 ? "Not Found"
                       : code == 405 ? "Method Not Allowed"
                       : code == 503 ? "Service Unavailable"
                                     : "Internal Server Error";
  mg_printf(conn, "HTTP/1.1 %d %s\r\nContent-Type: %s\r\nContent-Length: %zu\r\n%s%s\r\n", code,
            reason, type, body.size(), kHeaders, extra.c_str());
  const mg_request_info* ri = mg_get_request_info(conn);
  if (std::strcmp(ri->request_method, "HEAD") != 0 && !body.empty()) {
    mg_write(conn, body.data(), body.size());
  }
  return code;
}

int SendError(mg_connection* conn, int code, const std::string& message) {
  return Send(conn, code, "text/html; charset=utf-8", RenderError(code, message));
}

// A query parameter (URL-decoded), or "" when absent; "\x01" for one longer than 255 bytes
// (refused as a bad request below).
std::string Param(const mg_request_info* ri, const char* name) {
  if (!ri->query_string) return "";
  char buf[256];
  const int n = mg_get_var(ri->query_string, std::strlen(ri->query_string), name, buf, sizeof buf);
  if (n == -2) return "\x01";
  return n > 0 ? std::string(buf, static_cast<size_t>(n)) : "";
}

const char* ContentType(const std::string& name) {
  auto ends = [&](const char* ext) {
    const size_t n = std::strlen(ext);
    return name.size() >= n && name.compare(name.size() - n, n, ext) == 0;
  };
  if (ends(".html")) return "text/html; charset=utf-8";
  if (ends(".json")) return "application/json";
  if (ends(".png")) return "image/png";
  if (ends(".stl")) return "model/stl";
  if (ends(".3mf")) return "model/3mf";
  return "application/octet-stream";
}

int ServeQueue(mg_connection* conn, const QueuePage::Impl& p) {
  const mg_request_info* ri = mg_get_request_info(conn);
  QueueView view;
  view.version = p.version;
  view.now_unix_ms = NowMs();
  ListQuery q;
  q.limit = 100;
  for (const char* name : {"limit", "state", "label"}) {
    if (Param(ri, name) == "\x01") return SendError(conn, 400, std::string(name) + " is too long");
  }
  if (const std::string limit = Param(ri, "limit"); !limit.empty()) {
    char* end = nullptr;
    const long v = std::strtol(limit.c_str(), &end, 10);
    if (*end != '\0' || v < 1 || v > 1000) {
      return SendError(conn, 400, "limit must be a whole number in [1, 1000]");
    }
    q.limit = static_cast<int>(v);
  }
  if (const std::string state = Param(ri, "state"); !state.empty()) {
    v1::JobState s;
    if (!v1::JobState_Parse(state, &s) || s == v1::JOB_STATE_UNSPECIFIED) {
      return SendError(conn, 400, "unknown state '" + state + "'");
    }
    q.states.push_back(s);
    view.state_filter = state;
  }
  if (const std::string label = Param(ri, "label"); !label.empty()) {
    const size_t eq = label.find('=');
    if (eq == std::string::npos || eq == 0) {
      return SendError(conn, 400, "label must be key=value");
    }
    q.labels.emplace_back(label.substr(0, eq), label.substr(eq + 1));
    view.label_filter = label;
  }
  auto page = p.scheduler->List(q);
  if (!page.ok()) return SendError(conn, 503, "the job store: " + page.status().message());
  view.jobs = std::move(page->jobs);
  for (v1::Job& job : view.jobs) job.mutable_result()->clear_report_json();  // not shown here
  view.more = page->next_before_seq != 0;
  return Send(conn, 200, "text/html; charset=utf-8", RenderQueue(view));
}

int ServeOutput(mg_connection* conn, const QueuePage::Impl& p, const v1::Job& job,
                const std::string& name) {
  for (const auto& o : job.result().outputs()) {
    if (o.name() != name) continue;
    auto reader = p.blobs->OpenRead(o.digest());
    if (!reader.ok())
      return SendError(conn, 404, "output " + name + ": " + reader.status().message());
    const char* type = ContentType(name);
    const bool inline_view = std::strncmp(type, "text/html", 9) == 0 ||
                             std::strcmp(type, "image/png") == 0 ||
                             std::strcmp(type, "application/json") == 0;
    const std::string disposition = inline_view ? ""
                                                : "Content-Disposition: attachment; filename=\"" +
                                                      job.id() + "-" + name + "\"\r\n";
    const int64_t size = (*reader)->size();
    mg_printf(conn, "HTTP/1.1 200 OK\r\nContent-Type: %s\r\nContent-Length: %lld\r\n%s%s\r\n", type,
              static_cast<long long>(size), kHeaders, disposition.c_str());
    if (std::strcmp(mg_get_request_info(conn)->request_method, "HEAD") == 0) return 200;
    std::string chunk;
    for (int64_t off = 0; off < size;) {
      if (!(*reader)->ReadAt(off, 1 << 20, &chunk).ok() || chunk.empty()) break;
      if (mg_write(conn, chunk.data(), chunk.size()) <= 0) break;  // the client went away
      off += static_cast<int64_t>(chunk.size());
    }
    return 200;
  }
  return SendError(conn, 404, "job " + job.id() + " has no output '" + name + "'");
}

int Handle(mg_connection* conn, void* data) {
  const auto& p = *static_cast<const QueuePage::Impl*>(data);
  const mg_request_info* ri = mg_get_request_info(conn);
  if (std::strcmp(ri->request_method, "GET") != 0 && std::strcmp(ri->request_method, "HEAD") != 0) {
    return SendError(conn, 405, "this page is read-only: GET and HEAD only");
  }
  const std::string uri = ri->local_uri ? ri->local_uri : "/";
  if (uri == "/") return ServeQueue(conn, p);
  static const std::regex job_re("/jobs/(j-[0-9a-f]{16})(/outputs/([A-Za-z0-9._-]{1,128}))?");
  std::smatch m;
  if (!std::regex_match(uri, m, job_re)) return SendError(conn, 404, "no page " + uri);
  auto job = p.scheduler->Get(m[1]);
  if (!job.ok()) {
    const int code = job.status().code() == StatusCode::kNotFound ? 404 : 503;
    return SendError(conn, code, job.status().message());
  }
  if (!m[2].matched) return Send(conn, 200, "text/html; charset=utf-8", RenderJob(*job, NowMs()));
  return ServeOutput(conn, p, *job, m[3]);
}

int LogMessage(const mg_connection*, const char* message) {
  Logger("http")->warn("{}", message);
  return 1;
}

}  // namespace

QueuePage::QueuePage(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

QueuePage::~QueuePage() {
  if (impl_->ctx) mg_stop(impl_->ctx);
}

int QueuePage::port() const { return impl_->port; }

StatusOr<std::unique_ptr<QueuePage>> QueuePage::Start(const std::string& listen,
                                                      Scheduler* scheduler, BlobStore* blobs,
                                                      std::string version) {
  if (listen.empty()) return InvalidArgumentError("--http-listen must not be empty");
  auto impl = std::make_unique<Impl>();
  impl->scheduler = scheduler;
  impl->blobs = blobs;
  impl->version = std::move(version);
  mg_init_library(0);
  const char* options[] = {"listening_ports",    listen.c_str(), "num_threads", "4",
                           "request_timeout_ms", "10000",        nullptr};
  mg_callbacks callbacks{};
  callbacks.log_message = LogMessage;
  mg_context* ctx = mg_start(&callbacks, nullptr, options);
  if (!ctx) {
    return Status(StatusCode::kUnavailable,
                  "cannot serve the queue page on " + listen +
                      ": the port is taken or the address is not this host's");
  }
  impl->ctx = ctx;
  mg_set_request_handler(ctx, "/", Handle, impl.get());
  mg_server_port ports[4] = {};
  if (mg_get_server_ports(ctx, 4, ports) > 0) impl->port = ports[0].port;
  return std::unique_ptr<QueuePage>(new QueuePage(std::move(impl)));
}

}  // namespace deltavol::server
