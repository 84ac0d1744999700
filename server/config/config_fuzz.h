#pragma once
// The configuration parser's fuzz entry point: shared by the libFuzzer target
// (config_fuzzer.cc, clang only) and the corpus replay test
// (config_corpus_test.cc), which runs in every build.

#include <cstddef>
#include <cstdint>

namespace tether::config {

// Parses `data` as YAML configuration text (ValidateConfig and ParseConfig)
// and aborts, after printing what broke, if an invariant does not hold:
//  - no exception leaves the parser;
//  - ParseConfig succeeds exactly when ValidateConfig finds no problem, and
//    its message then has one line per problem;
//  - every problem has a message and names where it is: a line or a key path;
//  - an accepted configuration holds only finite numbers and durations, at
//    least 2 anchors, and a positive image size.
void FuzzConfigParser(const uint8_t* data, size_t size);

}  // namespace tether::config
