// --store: which job store a deltavold uses (docs/scale-out.md).
//   ""  or "sqlite"            the embedded SQLite store at <data_dir>/jobs.sqlite (default)
//   "sqlite:PATH"              an SQLite store at PATH (one process; a local disk)
//   "postgres://..." or "postgresql://..."   the shared PostgreSQL store (libpq URI)
#pragma once

#include <memory>
#include <string>

#include "storage/job_store.h"

namespace deltavol::server {

// INVALID_ARGUMENT for an unknown scheme (the message lists the accepted ones); the stores'
// own errors otherwise (UNAVAILABLE: PostgreSQL unreachable; FAILED_PRECONDITION: a schema
// newer than this binary).
StatusOr<std::unique_ptr<JobStore>> OpenJobStore(const std::string& store,
                                                 const std::string& data_dir);

// The store's URL without a password, for logs.
std::string DescribeStore(const std::string& store, const std::string& data_dir);

}  // namespace deltavol::server
