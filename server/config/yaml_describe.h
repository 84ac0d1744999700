#pragma once
// How a YAML node is named in "expected X, got Y" messages, shared by every
// YAML reader (the configuration, camera intrinsics files).

#include <string>

#include "yaml-cpp/yaml.h"

namespace tether::config {

// "null", a quoted scalar (cut to 40 characters), "a sequence", "a mapping"
// or "nothing" (an undefined node: a key that is absent).
std::string DescribeYamlNode(const YAML::Node& node);

}  // namespace tether::config
