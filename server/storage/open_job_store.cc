#include "storage/open_job_store.h"

#include "storage/postgres_job_store.h"
#include "storage/sqlite_job_store.h"

namespace deltavol::server {
namespace {

bool StartsWith(const std::string& s, const char* prefix) { return s.rfind(prefix, 0) == 0; }

bool IsPostgres(const std::string& s) {
  return StartsWith(s, "postgres://") || StartsWith(s, "postgresql://");
}

}  // namespace

StatusOr<std::unique_ptr<JobStore>> OpenJobStore(const std::string& store,
                                                 const std::string& data_dir) {
  if (store.empty() || store == "sqlite") {
    DELTAVOL_ASSIGN_OR_RETURN(auto s, SqliteJobStore::Open(data_dir + "/jobs.sqlite"));
    return std::unique_ptr<JobStore>(std::move(s));
  }
  if (StartsWith(store, "sqlite:")) {
    const std::string path = store.substr(7);
    if (path.empty()) return InvalidArgumentError("--store sqlite:PATH needs a path");
    DELTAVOL_ASSIGN_OR_RETURN(auto s, SqliteJobStore::Open(path));
    return std::unique_ptr<JobStore>(std::move(s));
  }
  if (IsPostgres(store)) {
    DELTAVOL_ASSIGN_OR_RETURN(auto s, PostgresJobStore::Open(store));
    return std::unique_ptr<JobStore>(std::move(s));
  }
  return InvalidArgumentError("--store '" + PostgresJobStore::Redacted(store) +
                              "': expected sqlite, sqlite:PATH, postgres://... or "
                              "postgresql://...");
}

std::string DescribeStore(const std::string& store, const std::string& data_dir) {
  if (store.empty() || store == "sqlite") return "sqlite:" + data_dir + "/jobs.sqlite";
  if (StartsWith(store, "sqlite:")) return store;
  return PostgresJobStore::Redacted(store);
}

}  // namespace deltavol::server
