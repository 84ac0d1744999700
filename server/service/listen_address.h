#pragma once
// The address tetherd listens on: TCP (host:port) or a Unix-domain socket
// (unix:PATH). A controller on the robot's own computer reaches tetherd
// faster over a Unix socket than over TCP loopback (docs/performance.md,
// "A Unix socket for the controller on the robot"), and the socket file's
// permissions say who may connect (docs/security.md).

#include <string>

#include "absl/status/status.h"

namespace tether::service {

// Whether only this host can reach `address` (host:port or unix:PATH).
bool IsLoopbackAddress(const std::string& address);

// The path of a unix:PATH address (unix:///abs and unix:/abs alike), or ""
// for any other address.
std::string UnixSocketPath(const std::string& address);

// Before listening on a Unix socket at `path` (configured as `field`,
// e.g. "service.unix_socket"): OK when nothing is there or a socket is there
// that nobody listens on (left by a process that was killed; gRPC replaces
// it). FailedPrecondition, naming the field and the path, when the
// directory is missing, when something other than a socket is there, or
// when a process is listening on it (a second tetherd would otherwise
// unlink the first one's socket and take its clients).
absl::Status CheckUnixSocketPath(const std::string& path, const std::string& field);

// Sets the socket file's permission bits (e.g. 0660: the owner and the
// group may connect; connecting needs write permission). Error naming
// service.unix_socket_mode.
absl::Status SetUnixSocketMode(const std::string& path, unsigned mode);

}  // namespace tether::service
