#pragma once
// The one mapping from absl::Status to grpc::Status.

#include <string>

#include "absl/status/status.h"
#include "grpcpp/server_context.h"
#include "grpcpp/support/server_callback.h"
#include "grpcpp/support/status.h"
#include "server/identity/operator_store.h"
#include "tether/v1/tracker.pb.h"

namespace tether::service {

grpc::Status ToGrpc(const absl::Status& s);

// Finishes a unary call with `s` on the default reactor.
grpc::ServerUnaryReactor* Reply(grpc::CallbackServerContext* ctx, const grpc::Status& s);
grpc::Status Invalid(const std::string& message);

void ToProto(const identity::OperatorRecord& r, v1::Operator* out);

// Streams refused before they started: each finishes at once with `status`.
template <typename T>
class RejectedWriter final : public grpc::ServerWriteReactor<T> {
 public:
  explicit RejectedWriter(const grpc::Status& status) { this->Finish(status); }
  void OnDone() override { delete this; }
};
template <typename T>
class RejectedReader final : public grpc::ServerReadReactor<T> {
 public:
  explicit RejectedReader(const grpc::Status& status) { this->Finish(status); }
  void OnDone() override { delete this; }
};

}  // namespace tether::service
