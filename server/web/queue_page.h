// The daemon's read-only web page of its queue (deltavold --http-listen HOST:PORT), served by
// civetweb (Debian libcivetweb-dev):
//   GET /                          the jobs, newest first (?state=RUNNING, ?label=key=value,
//                                  ?limit=N up to 1000, default 100); reloads every 5 s
//   GET /jobs/<id>                 one job: times, inputs, trace, error, warnings, outputs
//   GET /jobs/<id>/outputs/<name>  an output's bytes (report.html and PNGs shown in the browser,
//                                  the rest downloaded)
// Only GET and HEAD (405 otherwise): nothing here changes a job. The pages carry no scripts and
// fetch nothing (Content-Security-Policy: default-src 'none'). The server has no
// authentication (docs/security.md): listen on a trusted address.
#pragma once

#include <memory>
#include <string>

#include "common/status.h"

namespace deltavol::server {

class BlobStore;
class Scheduler;

class QueuePage {
 public:
  // INVALID_ARGUMENT / UNAVAILABLE when `listen` cannot be served (civetweb's own format:
  // "127.0.0.1:8080", "8080" for every address, port 0 for any free one).
  static StatusOr<std::unique_ptr<QueuePage>> Start(const std::string& listen, Scheduler* scheduler,
                                                    BlobStore* blobs, std::string version);
  ~QueuePage();  // stops serving (waits for requests in progress)
  QueuePage(const QueuePage&) = delete;
  QueuePage& operator=(const QueuePage&) = delete;

  int port() const;

  struct Impl;

 private:
  explicit QueuePage(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace deltavol::server
