// Replays the fuzz corpus (server/drivers/fuzz_corpus/uwb) through the fuzz
// entry point in every build, so the inputs the fuzzer found stay covered.
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include "gtest/gtest.h"
#include "server/drivers/uwb_parser_fuzz.h"

namespace tether::drivers {
namespace {

TEST(UwbParserCorpusTest, EveryCorpusInputRuns) {
  const std::filesystem::path dir = TETHER_UWB_FUZZ_CORPUS;
  ASSERT_TRUE(std::filesystem::is_directory(dir)) << dir;
  int inputs = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    std::ifstream in(entry.path(), std::ios::binary);
    const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    FuzzUwbParsers(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size());
    ++inputs;
  }
  EXPECT_GE(inputs, 5) << "the corpus lost its seeds";
}

}  // namespace
}  // namespace tether::drivers
