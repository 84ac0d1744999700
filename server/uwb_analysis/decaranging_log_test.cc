#include "server/uwb_analysis/decaranging_log.h"

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "zlib.h"

namespace tether::uwb_analysis {
namespace {

using ::testing::AllOf;
using ::testing::Contains;
using ::testing::Field;
using ::testing::HasSubstr;
using ::testing::IsEmpty;
using ::testing::SizeIs;

std::string AssetsDir() {
  const char* env = std::getenv("TETHER_ASSETS_DIR");
  return env != nullptr && env[0] != '\0' ? env : TETHER_DEFAULT_ASSETS_DIR;
}

::testing::Matcher<LogProblem> Problem(int line, const std::string& part) {
  return AllOf(Field("line", &LogProblem::line, line),
               Field("message", &LogProblem::message, HasSubstr(part)));
}

std::string N(double x) { return absl::StrFormat("%.10g", x); }

// One frame as DecaRanging writes it (CR-LF), with `taps` CIR lines.
std::string Frame(const std::string& status, double hlp, double rsl, double fsl, int taps,
                  int declared = -1) {
  std::string s = absl::StrCat("RX ", status, " WInd(0735), HLP(", N(hlp),
                               "), PSC(0274), SLP(0000.0000), RSL(", N(rsl), "), FSL(", N(fsl),
                               "), RSMPL(31)\r\nAccum Len ", declared < 0 ? taps : declared,
                               "\r\n");
  for (int i = 0; i < taps; ++i) absl::StrAppend(&s, i % 7 - 3, ", ", 100 - i, "\r\n");
  return s;
}

std::string RangeLineText(double dist, double raw) {
  return absl::StrCat("Anchor ToF: 8.986 ns Dist: ", N(dist), " m DistRaw: ", N(raw),
                      " m DistScal: ", N(raw), " m Bias: -0.090 m ClockOffset: 1.814 ppm\r\n\r\n");
}

TEST(DecaRangingLogTest, ReadsFramesAndRanges) {
  const std::string text = "File:x.log, created by DecaRanging\r\n\r\n" +
                           Frame("OK", 745.3125, -78.9641, -81.7507, 16) + "\r\nRX DATA: 41cc\r\n" +
                           Frame("OK", 751.25, -78.7, -81.5, 16) + RangeLineText(2.693148, 2.603148);
  const DecaRangingLog log = ParseDecaRangingLog(text);
  EXPECT_THAT(log.problems, IsEmpty());
  ASSERT_THAT(log.frames, SizeIs(2));
  ASSERT_THAT(log.ranges, SizeIs(1));
  const CirFrame& f = log.frames[0];
  EXPECT_EQ(f.line, 3);
  EXPECT_TRUE(f.rx_ok);
  EXPECT_DOUBLE_EQ(*f.rsl_dbm, -78.9641);
  EXPECT_DOUBLE_EQ(*f.fsl_dbm, -81.7507);
  EXPECT_DOUBLE_EQ(*f.first_path_index, 745.3125);
  EXPECT_EQ(*f.preamble_count, 274);
  EXPECT_TRUE(f.cir_complete);
  ASSERT_THAT(f.cir, SizeIs(16));
  EXPECT_EQ(f.cir[0], std::complex<double>(-3, 100));
  const RangeLine& r = log.ranges[0];
  EXPECT_DOUBLE_EQ(r.dist_m, 2.693148);
  EXPECT_DOUBLE_EQ(*r.dist_raw_m, 2.603148);
  EXPECT_DOUBLE_EQ(*r.bias_m, -0.09);
  EXPECT_EQ(r.frame, 1);  // the exchange's final message
}

TEST(DecaRangingLogTest, TruncatedCirIsReportedAndParsingGoesOn) {
  // Declares 16 taps, has 5, then a range line.
  const std::string text = Frame("OK", 745.0, -80.0, -82.0, 5, 16) + RangeLineText(3.0, 2.9);
  const DecaRangingLog log = ParseDecaRangingLog(text);
  ASSERT_THAT(log.frames, SizeIs(1));
  EXPECT_FALSE(log.frames[0].cir_complete);
  EXPECT_THAT(log.frames[0].cir, SizeIs(5));
  EXPECT_THAT(log.problems, Contains(Problem(8, "cut short: 5 of 16 taps")));
  ASSERT_THAT(log.ranges, SizeIs(1));  // the line that cut the CIR is still read
  EXPECT_EQ(log.ranges[0].frame, 0);
}

TEST(DecaRangingLogTest, FileEndingInsideTheCir) {
  const DecaRangingLog log = ParseDecaRangingLog(Frame("OK", 745.0, -80.0, -82.0, 3, 10));
  EXPECT_THAT(log.problems, Contains(Problem(5, "file ends inside the CIR of line 1")));
}

TEST(DecaRangingLogTest, GarbageBytesAreDroppedAndReported) {
  std::string text = "RX E";
  text.push_back('\0');  // as in the real logs
  text += " WInd(0735), PSC(0264), STO(0001), RSL(-078.4136), FSL(-081.8368), RSMPL(34)\r\n";
  text += "\xde\xad\xbe\xef\x01\x02\r\n";
  text += "Accum Len 16\r\n";
  for (int i = 0; i < 16; ++i) text += i == 3 ? "12,\x7f 5\r\n" : "1, 2\r\n";
  const DecaRangingLog log = ParseDecaRangingLog(text);
  EXPECT_THAT(log.problems, Contains(Problem(1, "1 non-text byte(s) ignored")));
  EXPECT_THAT(log.problems, Contains(Problem(2, "6 non-text byte(s) ignored")));
  EXPECT_THAT(log.problems, Contains(Problem(7, "1 non-text byte(s) ignored")));
  ASSERT_THAT(log.frames, SizeIs(1));
  EXPECT_FALSE(log.frames[0].rx_ok);  // an error frame
  EXPECT_FALSE(log.frames[0].first_path_index.has_value());
  EXPECT_DOUBLE_EQ(*log.frames[0].rsl_dbm, -78.4136);
  EXPECT_TRUE(log.frames[0].cir_complete);
  EXPECT_EQ(log.frames[0].cir[3], std::complex<double>(12, 5));
}

TEST(DecaRangingLogTest, MissingAndMalformedFields) {
  const std::string text =
      "RX OK WInd(0735), HLP(0745.0), PSC(0300), RSL(-001.#INF), RSMPL(36)\r\n"  // 1
      "Accum Len abc\r\n"                                                        // 2
      "Anchor ToF: 8.9 ns Dist: m DistRaw: 2.5 m\r\n"                            // 3
      "Anchor ToF: 8.9 ns DistRaw: 2.5 m\r\n"                                    // 4
      "Anchor ToF: 8.9 ns Dist: 2.6 m DistRaw: x m Bias: y m\r\n"                // 5
      "Accum Len 4\r\n"                                                          // 6
      "1, 2\r\n1, 2\r\n1, 2\r\n1, 2\r\n"                                         // 7-10
      "RX OK WInd(0735), HLP(-3), RSL(-80), FSL(-82)\r\n";                       // 11
  const DecaRangingLog log = ParseDecaRangingLog(text);
  EXPECT_THAT(log.problems, Contains(Problem(1, "RSL(-001.#INF): not a finite number")));
  EXPECT_THAT(log.problems, Contains(Problem(1, "frame header without FSL")));
  EXPECT_THAT(log.problems, Contains(Problem(2, "\"Accum Len abc\"")));
  EXPECT_THAT(log.problems, Contains(Problem(3, "Dist: \"m\": not a finite number")));
  EXPECT_THAT(log.problems, Contains(Problem(4, "range line without Dist:")));
  EXPECT_THAT(log.problems, Contains(Problem(5, "DistRaw: \"x\"")));
  EXPECT_THAT(log.problems, Contains(Problem(5, "Bias: \"y\"")));
  EXPECT_THAT(log.problems, Contains(Problem(6, "CIR without a frame header")));
  EXPECT_THAT(log.problems, Contains(Problem(11, "negative tap index")));
  ASSERT_THAT(log.ranges, SizeIs(1));
  EXPECT_DOUBLE_EQ(log.ranges[0].dist_m, 2.6);
  EXPECT_FALSE(log.ranges[0].dist_raw_m.has_value());
  EXPECT_EQ(log.ranges[0].frame, -1);  // its frame's RX OK was consumed by the bad range line
  ASSERT_THAT(log.frames, SizeIs(3));
  EXPECT_FALSE(log.frames[0].rsl_dbm.has_value());
  EXPECT_EQ(log.frames[0].declared_taps, 0);  // its "Accum Len" was refused
  EXPECT_TRUE(log.frames[1].cir_complete);    // the header-less CIR
  EXPECT_EQ(log.lines, 11);
}

TEST(DecaRangingLogTest, NeverCrashesOnMutatedInput) {
  std::string valid;
  for (int k = 0; k < 4; ++k) {
    valid += Frame("OK", 745.0 + k, -80.0, -83.0 - k, 20) + Frame("OK", 746.0, -80.0, -83.0, 20) +
             RangeLineText(2.0 + k, 1.9 + k);
  }
  std::mt19937 rng(7);
  for (int trial = 0; trial < 300; ++trial) {
    std::string s = valid;
    const int edits = 1 + static_cast<int>(rng() % 40);
    for (int e = 0; e < edits && !s.empty(); ++e) {
      const size_t at = rng() % s.size();
      switch (rng() % 4) {
        case 0:
          s[at] = static_cast<char>(rng() % 256);
          break;
        case 1:
          s.erase(at, 1 + rng() % 30);
          break;
        case 2:
          s.insert(at, std::string(1 + rng() % 5, static_cast<char>(rng() % 256)));
          break;
        default:
          s.resize(at);  // truncation
          break;
      }
    }
    const DecaRangingLog log = ParseDecaRangingLog(s);
    for (const RangeLine& r : log.ranges) {
      ASSERT_GE(r.frame, -1);
      ASSERT_LT(r.frame, static_cast<int>(log.frames.size()));
    }
    for (const CirFrame& f : log.frames) {
      ASSERT_LE(static_cast<int>(f.cir.size()), f.declared_taps);
      ASSERT_EQ(f.cir_complete, f.declared_taps > 0 && static_cast<int>(f.cir.size()) == f.declared_taps);
    }
  }
  // Pure binary noise: bounded problem list.
  std::string noise(200000, '\0');
  for (char& c : noise) c = static_cast<char>(rng() % 256);
  const DecaRangingLog log = ParseDecaRangingLog(noise);
  EXPECT_LE(log.problems.size(), 1001u);
}

std::string TempPath(const std::string& name) {
  return (std::filesystem::temp_directory_path() /
          absl::StrCat("tether_uwb_", ::testing::UnitTest::GetInstance()->random_seed(), "_", name))
      .string();
}

TEST(DecaRangingLogTest, ReadsGzipAndPlainFiles) {
  const std::string text = Frame("OK", 745.0, -80.0, -82.0, 16) + RangeLineText(2.5, 2.4);
  const std::string gz = TempPath("log.gz");
  gzFile f = gzopen(gz.c_str(), "wb");
  ASSERT_NE(f, nullptr);
  ASSERT_EQ(gzwrite(f, text.data(), text.size()), static_cast<int>(text.size()));
  gzclose(f);
  absl::StatusOr<std::string> read = ReadMaybeGzipFile(gz);
  ASSERT_TRUE(read.ok()) << read.status();
  EXPECT_EQ(*read, text);
  absl::StatusOr<DecaRangingLog> log = ReadDecaRangingLog(gz);
  ASSERT_TRUE(log.ok());
  EXPECT_THAT(log->ranges, SizeIs(1));

  // A truncated gzip stream is an error, not a crash.
  std::ifstream in(gz, std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::string cut = TempPath("cut.gz");
  std::ofstream(cut, std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  EXPECT_FALSE(ReadMaybeGzipFile(cut).ok());

  const std::string plain = TempPath("log.txt");
  std::ofstream(plain, std::ios::binary) << text;
  read = ReadMaybeGzipFile(plain);
  ASSERT_TRUE(read.ok());
  EXPECT_EQ(*read, text);

  EXPECT_TRUE(absl::IsNotFound(ReadMaybeGzipFile(TempPath("missing")).status()));
  std::remove(gz.c_str());
  std::remove(cut.c_str());
  std::remove(plain.c_str());
}

TEST(DecaRangingLogTest, RealLog) {
  const std::string path = AssetsDir() + "/uwb/kolakowski_cirs_2018/1.log.gz";
  if (!std::ifstream(path).good()) {
    GTEST_SKIP() << "missing " << path << " (shared assets: set TETHER_ASSETS_DIR)";
  }
  absl::StatusOr<DecaRangingLog> log = ReadDecaRangingLog(path);
  ASSERT_TRUE(log.ok()) << log.status();
  EXPECT_EQ(log->ranges.size(), 126u);
  EXPECT_EQ(log->frames.size(), 253u);
  int complete = 0;
  for (const CirFrame& f : log->frames) complete += f.cir_complete && f.cir.size() == 1016;
  EXPECT_EQ(complete, 253);
  for (const RangeLine& r : log->ranges) {
    ASSERT_GE(r.frame, 0);
    EXPECT_TRUE(log->frames[r.frame].rx_ok);
    EXPECT_GT(r.dist_m, 2.0);
    EXPECT_LT(r.dist_m, 3.0);
  }
  // One RX E header with a NUL byte, nothing else wrong.
  ASSERT_THAT(log->problems, SizeIs(1));
  EXPECT_THAT(log->problems[0].message, HasSubstr("non-text"));
}

}  // namespace
}  // namespace tether::uwb_analysis
