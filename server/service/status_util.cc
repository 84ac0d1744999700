#include "server/service/status_util.h"

#include "server/protoconv/protoconv.h"

namespace tether::service {

grpc::Status ToGrpc(const absl::Status& s) {
  if (s.ok()) return grpc::Status::OK;
  // absl and gRPC share the canonical code numbering.
  return grpc::Status(static_cast<grpc::StatusCode>(s.code()), std::string(s.message()));
}

grpc::ServerUnaryReactor* Reply(grpc::CallbackServerContext* ctx, const grpc::Status& s) {
  grpc::ServerUnaryReactor* r = ctx->DefaultReactor();
  r->Finish(s);
  return r;
}

grpc::Status Invalid(const std::string& message) {
  return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, message);
}

void ToProto(const identity::OperatorRecord& r, v1::Operator* out) {
  out->set_name(identity::OperatorName(r.id));
  out->set_display_name(r.display_name);
  *out->mutable_create_time() = protoconv::ToProto(r.create_time);
  out->set_face_templates(static_cast<int32_t>(r.face_templates.size()));
  out->set_body_templates(static_cast<int32_t>(r.body_templates.size()));
}

}  // namespace tether::service
