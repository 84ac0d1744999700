#pragma once
// The one mapping from absl::Status to grpc::Status.

#include <string>

#include "absl/status/status.h"
#include "grpcpp/server_context.h"
#include "grpcpp/support/status.h"
#include "server/identity/operator_store.h"
#include "tether/v1/tracker.pb.h"

namespace tether::service {

grpc::Status ToGrpc(const absl::Status& s);

// Finishes a unary call with `s` on the default reactor.
grpc::ServerUnaryReactor* Reply(grpc::CallbackServerContext* ctx, const grpc::Status& s);
grpc::Status Invalid(const std::string& message);

void ToProto(const identity::OperatorRecord& r, v1::Operator* out);

}  // namespace tether::service
