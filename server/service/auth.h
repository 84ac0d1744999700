#pragma once
// Who may call what (docs/security.md): bearer tokens, each with a role.
//
//   viewer      reads and streams: operators, tracks, target, poses, status,
//               identity queries on images
//   controller  viewer + what moves the robot: SetTarget, ClearTarget,
//               PublishOdometry
//   admin       controller + biometric data: CreateOperator, DeleteOperator,
//               EnrollOperator, UploadEnrollmentImages
//
// A call carries "authorization: Bearer <token>". No tokens configured: every
// call is allowed (a loopback-only or TLS-protected development set-up).
// Tokens are compared in constant time and never logged. Thread-safe (immutable).

#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "grpcpp/grpcpp.h"

namespace tether::service {

enum class Role { kViewer = 0, kController = 1, kAdmin = 2 };
const char* RoleName(Role role);

class TokenAuthorizer {
 public:
  // Allows everything.
  TokenAuthorizer() = default;
  // "role token" per line; '#' comments and blank lines skipped. Errors name
  // the line (never the token). A file readable by group or others is refused.
  static absl::StatusOr<TokenAuthorizer> FromFile(const std::string& path);
  static absl::StatusOr<TokenAuthorizer> FromText(const std::string& text,
                                                  const std::string& name = "<tokens>");

  bool enabled() const { return !entries_.empty(); }
  // OK, or UNAUTHENTICATED (no or unknown token) / PERMISSION_DENIED (the
  // token's role is below `needed`), naming the method and the roles.
  grpc::Status Check(const grpc::ServerContextBase& ctx, Role needed,
                     const char* method) const;
  // The role of a bearer token ("" metadata value = none).
  std::optional<Role> RoleOf(const std::string& authorization) const;

 private:
  struct Entry {
    std::string token;
    Role role;
  };
  std::vector<Entry> entries_;
};

}  // namespace tether::service
