// libFuzzer target (clang -fsanitize=fuzzer): see docs/testing.md.
#include "server/drivers/uwb_parser_fuzz.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  tether::drivers::FuzzUwbParsers(data, size);
  return 0;
}
