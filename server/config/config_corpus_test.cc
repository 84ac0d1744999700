// Replays the fuzz corpus (server/config/fuzz_corpus) through the fuzz entry
// point in every build, so the inputs the fuzzer found stay covered; and
// checks that the malformed seeds are rejected with a positioned message.
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include "gtest/gtest.h"
#include "server/config/config.h"
#include "server/config/config_fuzz.h"

namespace tether::config {
namespace {

std::string ReadFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

TEST(ConfigCorpusTest, EveryCorpusInputRuns) {
  const std::filesystem::path dir = TETHER_CONFIG_FUZZ_CORPUS;
  ASSERT_TRUE(std::filesystem::is_directory(dir)) << dir;
  int inputs = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    const std::string bytes = ReadFile(entry.path());
    SCOPED_TRACE(entry.path().filename().string());
    FuzzConfigParser(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size());
    ++inputs;
  }
  EXPECT_GE(inputs, 10) << "the corpus lost its seeds";
}

// The seeds named valid_* are configurations tetherd accepts; bad_* and
// crash_* must be rejected, every problem with its line or key path.
TEST(ConfigCorpusTest, SeedsAreAcceptedOrRejectedAsNamed) {
  const std::filesystem::path dir = TETHER_CONFIG_FUZZ_CORPUS;
  int valid = 0, bad = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    const std::string name = entry.path().filename().string();
    const std::string text = ReadFile(entry.path());
    SCOPED_TRACE(name);
    const absl::StatusOr<TetherConfig> parsed = ParseConfig(text, name);
    if (name.rfind("valid_", 0) == 0) {
      EXPECT_TRUE(parsed.ok()) << parsed.status();
      ++valid;
    } else if (name.rfind("bad_", 0) == 0 || name.rfind("crash_", 0) == 0) {
      ASSERT_FALSE(parsed.ok());
      EXPECT_TRUE(absl::IsInvalidArgument(parsed.status())) << parsed.status();
      // "NAME:LINE:COL: ..." or "NAME: PATH: ...".
      EXPECT_EQ(std::string(parsed.status().message()).rfind(name + ":", 0), 0u)
          << parsed.status();
      for (const ConfigProblem& p : ValidateConfig(text, nullptr)) {
        EXPECT_TRUE(p.line > 0 || !p.path.empty()) << p.message;
      }
      ++bad;
    }
  }
  EXPECT_GE(valid, 4);
  EXPECT_GE(bad, 6);
}

}  // namespace
}  // namespace tether::config
