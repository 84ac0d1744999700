#include "server/config/config_fuzz.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/str_split.h"
#include "absl/time/time.h"
#include "server/config/config.h"

namespace tether::config {
namespace {

[[noreturn]] void Fail(const std::string& what) {
  std::fprintf(stderr, "config fuzz invariant broken: %s\n", what.c_str());
  std::abort();
}

void Check(bool ok, const char* what) {
  if (!ok) Fail(what);
}

void CheckFinite(double v, const char* what) { Check(std::isfinite(v), what); }

void CheckDuration(absl::Duration d, const char* what) {
  Check(d != absl::InfiniteDuration() && d != -absl::InfiniteDuration(), what);
  Check(d >= absl::ZeroDuration(), what);
}

// What an accepted configuration must hold whatever the text was.
void CheckAccepted(const TetherConfig& c) {
  Check(c.uwb.anchors.size() >= 2, "accepted: fewer than 2 anchors");
  for (const models::UwbAnchor& a : c.uwb.anchors) {
    CheckFinite(a.p_RA.x(), "accepted: anchor x not finite");
    CheckFinite(a.p_RA.y(), "accepted: anchor y not finite");
    Check(std::isfinite(a.sigma_m) && a.sigma_m > 0, "accepted: anchor sigma_m");
    for (double p : a.offset.polynomial) CheckFinite(p, "accepted: offset polynomial");
  }
  const models::Intrinsics& k = c.camera.intrinsics;
  Check(k.width > 0 && k.height > 0, "accepted: image size");
  Check(std::isfinite(k.fx) && k.fx > 0 && std::isfinite(k.fy) && k.fy > 0,
        "accepted: focal lengths");
  CheckFinite(k.cx, "accepted: cx");
  CheckFinite(k.cy, "accepted: cy");
  Check(c.camera.max_depth_m > c.camera.min_depth_m, "accepted: depth range");
  Check(c.camera.X_RC.matrix().allFinite(), "accepted: camera pose not finite");
  CheckFinite(c.simulator.uwb_rate_hz, "accepted: simulator.uwb_rate_hz");
  CheckFinite(c.simulator.camera_latency_s, "accepted: simulator.camera_latency_s");
  CheckFinite(c.simulator.uwb_latency_s, "accepted: simulator.uwb_latency_s");
  CheckDuration(c.serial.latency, "accepted: serial.latency");
  CheckDuration(c.serial.stall_timeout, "accepted: serial.stall_timeout");
  CheckDuration(c.camera_input.latency, "accepted: camera_input.latency");
  CheckDuration(c.camera_input.processing_budget, "accepted: camera_input.processing_budget");
  CheckDuration(c.fusion.max_pairing_gap, "accepted: fusion.max_pairing_gap");
  const TrackingConfig& t = c.tracking;
  for (absl::Duration d : {t.history, t.coast_after, t.delete_after, t.uwb_fresh,
                           t.camera_fresh, t.lost_after}) {
    CheckDuration(d, "accepted: a tracking duration is infinite or negative");
  }
  CheckDuration(c.service.heartbeat, "accepted: service.heartbeat");
  CheckDuration(c.operator_store.postgres.poll_interval, "accepted: poll_interval");
  Check(c.service.max_message_bytes > 0 && c.service.max_streams > 0, "accepted: service limits");
  Check(c.identity.release_score <= c.identity.accept_score, "accepted: identity scores");
}

void Run(const std::string& text) {
  TetherConfig partial;
  const std::vector<ConfigProblem> problems = ValidateConfig(text, &partial);
  for (const ConfigProblem& p : problems) {
    Check(!p.message.empty(), "a problem without a message");
    // Every problem says where: a line, or the key it concerns.
    if (p.line <= 0 && p.path.empty()) Fail("a problem with neither a line nor a path: " + p.message);
    Check(p.line >= 0 && p.column >= 0, "a negative line or column");
    Check(p.line == 0 || p.column > 0, "a line without a column");
  }

  const absl::StatusOr<TetherConfig> parsed = ParseConfig(text, "fuzz.yaml");
  if (problems.empty()) {
    if (!parsed.ok()) Fail("ParseConfig failed where ValidateConfig found no problem");
    Check(parsed->source_file == "fuzz.yaml", "source_file not set");
    CheckAccepted(*parsed);
  } else {
    if (parsed.ok()) Fail("ParseConfig accepted a configuration with problems");
    Check(absl::IsInvalidArgument(parsed.status()), "ParseConfig failed with a code other than "
                                                    "InvalidArgument");
    const std::vector<std::string> lines = absl::StrSplit(parsed.status().message(), '\n');
    // Messages may quote the input (which may hold newlines), so at least one
    // line per problem, each problem's text starting with the file name.
    Check(lines.size() >= problems.size(), "fewer message lines than problems");
    Check(lines.front().rfind("fuzz.yaml", 0) == 0, "the message does not start with the file");
  }
}

}  // namespace

void FuzzConfigParser(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    Run(text);
  } catch (const std::exception& e) {
    Fail(std::string("an exception left the parser: ") + e.what());
  } catch (...) {
    Fail("a non-standard exception left the parser");
  }
}

}  // namespace tether::config
