#pragma once
// The one mapping from absl::Status to grpc::Status.

#include "absl/status/status.h"
#include "grpcpp/support/status.h"

namespace tether::service {

grpc::Status ToGrpc(const absl::Status& s);

}  // namespace tether::service
