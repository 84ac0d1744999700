#pragma once
// `tether recording dump FILE`: prints a recording as JSON lines (one
// LogRecord per line, protobuf's JSON mapping).

#include <ostream>
#include <string>

#include "absl/types/span.h"

namespace tether::recording {

int RunRecordingCommand(absl::Span<const std::string> args, std::ostream& out, std::ostream& err);

}  // namespace tether::recording
