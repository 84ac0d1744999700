#pragma once
// Splits a subcommand's arguments into flags, for the `tether` tools:
// "--name value", "--name=value" and "--help"/"-h". Pure function.

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/types/span.h"

namespace tether::tools {

struct Flag {
  std::string name;   // "--at"
  std::string value;  // may be empty ("--svg=")
};

struct Flags {
  std::vector<Flag> flags;  // in the order given
  bool help = false;
};

// Errors: a name not in `known` ("unknown flag" / "unexpected argument") or a
// flag without a value ("NAME: missing value").
absl::StatusOr<Flags> SplitFlags(absl::Span<const std::string> args,
                                 const std::vector<std::string>& known);

}  // namespace tether::tools
