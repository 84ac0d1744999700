#include "server/service/auth.h"

#include <sys/stat.h>

#include <fstream>
#include <sstream>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"

namespace tether::service {
namespace {

// Equal strings, in time that depends on the lengths only.
bool ConstantTimeEquals(const std::string& a, const std::string& b) {
  if (a.size() != b.size()) return false;
  unsigned char diff = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    diff |= static_cast<unsigned char>(a[i] ^ b[i]);
  }
  return diff == 0;
}

}  // namespace

const char* RoleName(Role role) {
  switch (role) {
    case Role::kViewer: return "viewer";
    case Role::kController: return "controller";
    case Role::kAdmin: return "admin";
  }
  return "?";
}

absl::StatusOr<TokenAuthorizer> TokenAuthorizer::FromText(const std::string& text,
                                                          const std::string& name) {
  TokenAuthorizer out;
  int line_number = 0;
  for (absl::string_view line : absl::StrSplit(text, '\n')) {
    ++line_number;
    line = absl::StripAsciiWhitespace(line);
    if (line.empty() || line[0] == '#') continue;
    std::vector<absl::string_view> fields =
        absl::StrSplit(line, absl::ByAnyChar(" \t"), absl::SkipEmpty());
    if (fields.size() != 2) {
      return absl::InvalidArgumentError(absl::StrCat(
          name, ":", line_number, ": expected \"ROLE TOKEN\" (viewer, controller or admin)"));
    }
    Role role;
    if (fields[0] == "viewer") {
      role = Role::kViewer;
    } else if (fields[0] == "controller") {
      role = Role::kController;
    } else if (fields[0] == "admin") {
      role = Role::kAdmin;
    } else {
      return absl::InvalidArgumentError(
          absl::StrCat(name, ":", line_number, ": unknown role \"", fields[0],
                       "\" (viewer, controller or admin)"));
    }
    if (fields[1].size() < 16) {
      return absl::InvalidArgumentError(
          absl::StrCat(name, ":", line_number, ": token too short (at least 16 characters)"));
    }
    out.entries_.push_back({std::string(fields[1]), role});
  }
  if (out.entries_.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(name, ": no tokens"));
  }
  return out;
}

absl::StatusOr<TokenAuthorizer> TokenAuthorizer::FromFile(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) {
    return absl::NotFoundError(absl::StrCat("service.tokens_file: cannot read ", path));
  }
  if (st.st_mode & (S_IRWXG | S_IRWXO)) {
    return absl::PermissionDeniedError(absl::StrCat(
        "service.tokens_file: ", path, " is readable by group or others; chmod 600 it"));
  }
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  auto parsed = FromText(text.str(), path);
  if (!parsed.ok()) {
    return absl::Status(parsed.status().code(),
                        absl::StrCat("service.tokens_file: ", parsed.status().message()));
  }
  return parsed;
}

std::optional<Role> TokenAuthorizer::RoleOf(const std::string& authorization) const {
  constexpr absl::string_view kBearer = "Bearer ";
  if (!absl::StartsWith(authorization, kBearer)) return std::nullopt;
  const std::string token = authorization.substr(kBearer.size());
  std::optional<Role> found;
  for (const Entry& e : entries_) {  // every entry: no early exit on a match
    if (ConstantTimeEquals(e.token, token)) found = e.role;
  }
  return found;
}

grpc::Status TokenAuthorizer::Check(const grpc::ServerContextBase& ctx, Role needed,
                                    const char* method) const {
  if (!enabled()) return grpc::Status::OK;
  const auto& metadata = ctx.client_metadata();
  auto it = metadata.find("authorization");
  if (it == metadata.end()) {
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                        absl::StrCat(method, ": no \"authorization: Bearer <token>\" metadata"));
  }
  const std::optional<Role> role = RoleOf(std::string(it->second.data(), it->second.size()));
  if (!role) {
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                        absl::StrCat(method, ": unknown token"));
  }
  if (static_cast<int>(*role) < static_cast<int>(needed)) {
    return grpc::Status(grpc::StatusCode::PERMISSION_DENIED,
                        absl::StrCat(method, ": needs the ", RoleName(needed), " role; the token is ",
                                     RoleName(*role)));
  }
  return grpc::Status::OK;
}

}  // namespace tether::service
