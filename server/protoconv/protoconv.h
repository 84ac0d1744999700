#pragma once
// Conversions between the engine's plain values and tether.v1 messages.
// The one place that knows both; used by the service and by recordings.
// Pure functions: thread-compatible.

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "google/protobuf/timestamp.pb.h"
#include "server/measurements/estimates.h"
#include "server/measurements/measurements.h"
#include "tether/v1/recording.pb.h"
#include "tether/v1/tracker.pb.h"

namespace tether::protoconv {

google::protobuf::Timestamp ToProto(absl::Time t);
absl::Time FromProto(const google::protobuf::Timestamp& t);

void ToProto(const models::Gaussian2& g, v1::Point2* mean, v1::Covariance2* cov);
models::Gaussian2 FromProto(const v1::Point2& mean, const v1::Covariance2& cov);

v1::TargetState ToProto(TargetState s);
// `include_sources`: the per-sensor estimates behind the pose.
void ToProto(const TargetEstimate& e, bool include_sources, v1::TargetPose* out);
void ToProto(const TrackEstimate& t, v1::Track* out);
std::string TrackName(uint64_t id);

// Inputs and ground truth as recording records (time = capture time).
v1::LogRecord ToRecord(const Measurement& m, absl::Time arrival_time);
v1::LogRecord ToRecord(const GroundTruth& g);
// A recorded input back to a measurement; error naming the field when the
// record is not an input or is malformed.
absl::StatusOr<Measurement> FromRecord(const v1::LogRecord& r);

}  // namespace tether::protoconv
