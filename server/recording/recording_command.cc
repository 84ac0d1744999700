#include "server/recording/recording_command.h"

#include "google/protobuf/util/json_util.h"
#include "server/recording/recording.h"

namespace tether::recording {

int RunRecordingCommand(absl::Span<const std::string> args, std::ostream& out, std::ostream& err) {
  if (args.size() != 2 || args[0] != "dump") {
    err << "Usage: tether recording dump FILE\n"
           "Prints every record of a tetherd recording as one JSON object per line.\n";
    return (args.size() == 1 && (args[0] == "--help" || args[0] == "-h")) ? 0 : 2;
  }
  auto reader = RecordingReader::Open(args[1]);
  if (!reader.ok()) {
    err << "tether recording: " << reader.status().message() << "\n";
    return 1;
  }
  google::protobuf::util::JsonPrintOptions options;
  options.preserve_proto_field_names = true;
  while (true) {
    auto next = (*reader)->Next();
    if (!next.ok()) {
      err << "tether recording: " << next.status().message() << "\n";
      return 1;
    }
    if (!next->has_value()) return 0;
    std::string json;
    auto s = google::protobuf::util::MessageToJsonString(**next, &json, options);
    if (!s.ok()) {
      err << "tether recording: cannot print record at byte " << (*reader)->offset() << "\n";
      return 1;
    }
    out << json << "\n";
  }
}

}  // namespace tether::recording
