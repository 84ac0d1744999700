#include "server/identity/postgres_test_server.h"

#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "absl/strings/str_cat.h"

namespace tether::identity::testing {
namespace {

std::string FindBin() {
  if (const char* env = std::getenv("TETHER_PG_BIN"); env != nullptr && *env) return env;
  std::string best;
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator("/usr/lib/postgresql", ec)) {
    const std::string bin = entry.path().string() + "/bin";
    if (std::filesystem::exists(bin + "/initdb") && bin > best) best = bin;
  }
  if (!best.empty()) return best;
  for (const char* dir : {"/usr/local/bin", "/usr/bin"}) {
    if (std::filesystem::exists(std::string(dir) + "/initdb") &&
        std::filesystem::exists(std::string(dir) + "/pg_ctl")) {
      return dir;
    }
  }
  return "";
}

int FreePort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  ::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr));
  socklen_t len = sizeof(addr);
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  const int port = ntohs(addr.sin_port);
  ::close(fd);
  return port;
}

std::string Quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) {
    if (c == '\'') {
      out += "'\\''";
    } else {
      out += c;
    }
  }
  return out + "'";
}

}  // namespace

std::string PostgresTestServer::Run(const std::string& command) const {
  const std::string full = absl::StrCat(as_user_, command, " 2>&1");
  FILE* p = ::popen(full.c_str(), "r");
  if (p == nullptr) return "popen failed";
  std::string out;
  std::array<char, 4096> buf;
  size_t n;
  while ((n = std::fread(buf.data(), 1, buf.size(), p)) > 0) out.append(buf.data(), n);
  const int rc = ::pclose(p);
  if (rc == 0) return "";
  return out.empty() ? absl::StrCat("exit status ", rc) : out;
}

absl::StatusOr<std::unique_ptr<PostgresTestServer>> PostgresTestServer::Start() {
  auto server = std::unique_ptr<PostgresTestServer>(new PostgresTestServer());
  server->bin_ = FindBin();
  if (server->bin_.empty()) {
    return absl::NotFoundError(
        "PostgreSQL server binaries not found (Debian: apt-get install postgresql; or set "
        "TETHER_PG_BIN to the directory with initdb and pg_ctl)");
  }
  char tmpl[] = "/tmp/tether-pg-XXXXXX";
  if (::mkdtemp(tmpl) == nullptr) return absl::InternalError("mkdtemp failed");
  server->dir_ = tmpl;
  if (::geteuid() == 0) {
    // PostgreSQL will not run as root.
    if (::chown(server->dir_.c_str(), 65534, 65534) != 0) {
      return absl::InternalError("cannot chown the test directory to nobody");
    }
    if (!std::filesystem::exists("/usr/bin/setpriv")) {
      return absl::NotFoundError("running as root and setpriv (util-linux) is missing");
    }
    server->as_user_ = "/usr/bin/setpriv --reuid=65534 --regid=65534 --clear-groups ";
  }
  ::chmod(server->dir_.c_str(), 0700);
  const std::string data = server->dir_ + "/data";
  if (std::string err = server->Run(absl::StrCat(
          server->bin_, "/initdb -D ", Quote(data),
          " -U tether -A trust -E UTF8 --locale=C.UTF-8 --no-sync"));
      !err.empty()) {
    return absl::InternalError(absl::StrCat("initdb failed: ", err));
  }
  server->port_ = FreePort();
  if (absl::Status s = server->Restart(); !s.ok()) return s;
  return server;
}

PostgresTestServer::~PostgresTestServer() {
  if (running_) Stop().IgnoreError();
  std::error_code ec;
  if (!dir_.empty()) std::filesystem::remove_all(dir_, ec);
}

std::string PostgresTestServer::conninfo() const {
  return absl::StrCat("host=127.0.0.1 port=", port_, " user=tether dbname=postgres");
}

absl::Status PostgresTestServer::Restart() {
  const std::string data = dir_ + "/data";
  const std::string options = absl::StrCat(
      "-p ", port_, " -k ", dir_, " -c listen_addresses=127.0.0.1 -c fsync=off",
      " -c synchronous_commit=off -c full_page_writes=off");
  if (std::string err = Run(absl::StrCat(bin_, "/pg_ctl -D ", Quote(data), " -l ",
                                         Quote(dir_ + "/server.log"), " -w -t 60 -o ",
                                         Quote(options), " start"));
      !err.empty()) {
    std::ifstream log(dir_ + "/server.log");
    std::stringstream ss;
    ss << log.rdbuf();
    return absl::InternalError(absl::StrCat("pg_ctl start failed: ", err, "\n", ss.str()));
  }
  running_ = true;
  return absl::OkStatus();
}

absl::Status PostgresTestServer::Stop() {
  if (std::string err = Run(absl::StrCat(bin_, "/pg_ctl -D ", Quote(dir_ + "/data"),
                                         " -m fast -w -t 60 stop"));
      !err.empty()) {
    return absl::InternalError(absl::StrCat("pg_ctl stop failed: ", err));
  }
  running_ = false;
  return absl::OkStatus();
}

std::string PostgresTestServer::Psql(const std::string& sql) const {
  return Run(absl::StrCat(bin_, "/psql -X -q -v ON_ERROR_STOP=1 -h 127.0.0.1 -p ", port_,
                          " -U tether -d postgres -c ", Quote(sql)));
}

}  // namespace tether::identity::testing
