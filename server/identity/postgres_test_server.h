#pragma once
// Test helper: a throwaway PostgreSQL server (Debian's postgresql binaries)
// in a temporary directory, on 127.0.0.1 and a free port, trust
// authentication, user "tether". PostgreSQL refuses to run as root, so as
// root initdb and postgres run as `nobody` (setpriv). Binaries: $TETHER_PG_BIN,
// else the newest /usr/lib/postgresql/*/bin, else initdb on PATH.

#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace tether::identity::testing {

class PostgresTestServer {
 public:
  // NOT_FOUND when the binaries are missing (the caller skips); other errors
  // carry the server log.
  static absl::StatusOr<std::unique_ptr<PostgresTestServer>> Start();
  ~PostgresTestServer();

  // key=value conninfo for the database "postgres".
  std::string conninfo() const;
  int port() const { return port_; }
  // Fast shutdown (connections are closed) and start again on the same port.
  absl::Status Stop();
  absl::Status Restart();
  bool running() const { return running_; }
  // Runs SQL through psql (as the tether user); "" or the error output.
  std::string Psql(const std::string& sql) const;

 private:
  PostgresTestServer() = default;
  std::string Run(const std::string& command) const;  // "" on success, else output
  std::string bin_, dir_, as_user_;
  int port_ = 0;
  bool running_ = false;
};

}  // namespace tether::identity::testing
