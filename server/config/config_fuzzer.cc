// libFuzzer target (clang -fsanitize=fuzzer) for the configuration parser:
// see docs/reliability.md.
#include "server/config/config_fuzz.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  tether::config::FuzzConfigParser(data, size);
  return 0;
}
