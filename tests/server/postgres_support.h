// PostgreSQL for tests: DELTAVOL_TEST_POSTGRES names a server (scripts/test.sh starts a throwaway
// one), each test takes a database of its own (PgDatabase); fault tests that restart the server
// start one of their own (PgServer, scripts/pg-throwaway.sh).
#pragma once

#include <string>

namespace deltavol::testing {

// Runs SQL on `url` (setup and checks); a failure fails the test. Returns the first column of
// the first row, or "" when there is none.
std::string PgExec(const std::string& url, const std::string& sql);

// A fresh database on the server of DELTAVOL_TEST_POSTGRES, dropped afterwards.
class PgDatabase {
 public:
  PgDatabase() = default;
  ~PgDatabase();
  PgDatabase(const PgDatabase&) = delete;
  PgDatabase& operator=(const PgDatabase&) = delete;
  // False, with the reason, when DELTAVOL_TEST_POSTGRES is not set. `admin`: another server's
  // URL instead.
  bool Create(std::string* why, const std::string& admin = "");
  const std::string& url() const { return url_; }
  const std::string& admin() const { return admin_; }
  const std::string& name() const { return name_; }

 private:
  std::string admin_, name_, url_;
};

// A server of the test's own, for faults that take the server down.
class PgServer {
 public:
  PgServer();   // starts it; url() empty (and a test failure) if it cannot
  ~PgServer();  // stops it and removes its files
  const std::string& url() const { return url_; }
  bool Restart();  // fast stop, start again on the same port

 private:
  std::string dir_, url_;
};

}  // namespace deltavol::testing
