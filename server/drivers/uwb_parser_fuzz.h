#pragma once
// The serial parsers' fuzz entry point: shared by the libFuzzer target
// (uwb_parser_fuzzer.cc, clang only) and the corpus replay test, which runs
// in every build.

#include <cstddef>
#include <cstdint>

namespace tether::drivers {

// Feeds `data` as a serial byte stream through the framer and both line
// protocols; aborts if an invariant breaks (a parsed range not finite or out
// of [0, 1000] m, a line longer than the framer's limit).
void FuzzUwbParsers(const uint8_t* data, size_t size);

}  // namespace tether::drivers
