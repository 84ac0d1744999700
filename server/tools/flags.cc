#include "server/tools/flags.h"

#include <algorithm>
#include <optional>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"

namespace tether::tools {

absl::StatusOr<Flags> SplitFlags(absl::Span<const std::string> args,
                                 const std::vector<std::string>& known) {
  Flags out;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& arg = args[i];
    if (arg == "--help" || arg == "-h") {
      out.help = true;
      continue;
    }
    std::string name = arg;
    std::optional<std::string> value;
    if (absl::StartsWith(arg, "--")) {
      const size_t eq = arg.find('=');
      if (eq != std::string::npos) {
        name = arg.substr(0, eq);
        value = arg.substr(eq + 1);
      }
    }
    if (std::find(known.begin(), known.end(), name) == known.end()) {
      if (absl::StartsWith(arg, "-")) {
        return absl::InvalidArgumentError(absl::StrCat("unknown flag \"", arg, "\""));
      }
      return absl::InvalidArgumentError(absl::StrCat("unexpected argument \"", arg, "\""));
    }
    if (!value) {
      if (i + 1 >= args.size()) {
        return absl::InvalidArgumentError(absl::StrCat(name, ": missing value"));
      }
      value = args[++i];
    }
    out.flags.push_back({name, *value});
  }
  return out;
}

}  // namespace tether::tools
