#include "server/postgres_support.h"

#include <gtest/gtest.h>
#include <libpq-fe.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <filesystem>

#include "support/shapes.h"

namespace deltavol::testing {

std::string PgExec(const std::string& url, const std::string& sql) {
  PGconn* c = PQconnectdb(url.c_str());
  if (PQstatus(c) != CONNECTION_OK) {
    ADD_FAILURE() << "cannot connect to " << url << ": " << PQerrorMessage(c);
    PQfinish(c);
    return "";
  }
  PQsetNoticeProcessor(
      c, [](void*, const char*) {}, nullptr);
  PGresult* r = PQexec(c, sql.c_str());
  const ExecStatusType st = PQresultStatus(r);
  EXPECT_TRUE(st == PGRES_COMMAND_OK || st == PGRES_TUPLES_OK) << sql << ": " << PQerrorMessage(c);
  std::string first;
  if (st == PGRES_TUPLES_OK && PQntuples(r) > 0 && PQnfields(r) > 0) first = PQgetvalue(r, 0, 0);
  PQclear(r);
  PQfinish(c);
  return first;
}

bool PgDatabase::Create(std::string* why, const std::string& admin) {
  if (admin.empty()) {
    const char* env = std::getenv("DELTAVOL_TEST_POSTGRES");
    if (!env || !*env) {
      *why = "DELTAVOL_TEST_POSTGRES is not set (scripts/test.sh starts a throwaway PostgreSQL)";
      return false;
    }
    admin_ = env;
  } else {
    admin_ = admin;
  }
  static std::atomic<int> counter{0};
  name_ = "deltavol_test_" + std::to_string(::getpid()) + "_" + std::to_string(counter++);
  PgExec(admin_, "DROP DATABASE IF EXISTS " + name_ + " WITH (FORCE)");
  PgExec(admin_, "CREATE DATABASE " + name_);
  url_ = admin_.substr(0, admin_.rfind('/') + 1) + name_;
  return true;
}

PgDatabase::~PgDatabase() {
  if (!name_.empty()) PgExec(admin_, "DROP DATABASE IF EXISTS " + name_ + " WITH (FORCE)");
}

namespace {

std::string Script() { return std::string(DELTAVOL_SOURCE_DIR) + "/scripts/pg-throwaway.sh"; }

}  // namespace

PgServer::PgServer() {
  static std::atomic<int> counter{0};
  dir_ = TempPath("pg-" + std::to_string(counter++));
  std::filesystem::remove_all(dir_);
  FILE* p = ::popen((Script() + " start '" + dir_ + "'").c_str(), "r");
  char line[512] = {};
  if (p && std::fgets(line, sizeof line, p)) url_ = line;
  if (p) ::pclose(p);
  while (!url_.empty() && (url_.back() == '\n' || url_.back() == ' ')) url_.pop_back();
  EXPECT_FALSE(url_.empty()) << "scripts/pg-throwaway.sh could not start a server in " << dir_;
}

PgServer::~PgServer() { (void)std::system((Script() + " stop '" + dir_ + "'").c_str()); }

bool PgServer::Restart() {
  return std::system((Script() + " restart '" + dir_ + "'").c_str()) == 0;
}

}  // namespace deltavol::testing
