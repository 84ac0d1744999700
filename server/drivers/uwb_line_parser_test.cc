#include "server/drivers/uwb_line_parser.h"

#include <cmath>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace tether::drivers {
namespace {

using ::testing::HasSubstr;
using ::testing::StartsWith;

std::vector<LineFramer::Line> Frame(LineFramer& framer, const std::string& bytes) {
  std::vector<LineFramer::Line> lines;
  framer.Push(bytes, &lines);
  return lines;
}

TEST(LineFramerTest, SplitsOnEveryLineEndingAndKeepsOffsets) {
  LineFramer framer;
  auto lines = Frame(framer, "a,1\r\nbb\ncc\rdd");
  ASSERT_EQ(lines.size(), 3u);
  EXPECT_EQ(lines[0].text, "a,1");
  EXPECT_EQ(lines[0].offset, 0u);
  EXPECT_EQ(lines[1].text, "bb");
  EXPECT_EQ(lines[1].offset, 5u);
  EXPECT_EQ(lines[2].text, "cc");
  EXPECT_EQ(lines[2].offset, 8u);
  // "dd" waits for its end, even across pushes split inside "\r\n".
  lines = Frame(framer, "d\r");
  ASSERT_EQ(lines.size(), 1u);
  EXPECT_EQ(lines[0].text, "ddd");
  EXPECT_EQ(lines[0].offset, 11u);
  EXPECT_TRUE(Frame(framer, "\n").empty()) << "the \\n of a split \\r\\n is not a line";
  EXPECT_EQ(framer.bytes(), 16u);
}

TEST(LineFramerTest, DropsOverlongLinesWholeAndRecovers) {
  LineFramer framer(8);
  auto lines = Frame(framer, std::string(20, 'x'));
  EXPECT_TRUE(lines.empty());
  lines = Frame(framer, std::string(100, 'y') + "\nok\n");
  ASSERT_EQ(lines.size(), 1u);
  EXPECT_EQ(lines[0].text, "ok");
  EXPECT_EQ(lines[0].offset, 121u);
  EXPECT_EQ(framer.overlong_lines(), 1u);
}

TEST(LineFramerTest, ResetForgetsThePartialLine) {
  LineFramer framer;
  Frame(framer, "1,2.0");
  framer.Reset();
  auto lines = Frame(framer, "7,1.0,2.0\n");
  ASSERT_EQ(lines.size(), 1u);
  EXPECT_EQ(lines[0].text, "7,1.0,2.0");
}

TEST(CsvLineTest, ParsesRangesAndDiagnostics) {
  auto plain = ParseCsvLine("42,1.234,2.5");
  ASSERT_TRUE(plain.ok()) << plain.status();
  ASSERT_EQ(plain->kind, LineKind::kCycle);
  EXPECT_EQ(*plain->cycle.sequence, 42u);
  ASSERT_EQ(plain->cycle.ranges.size(), 2u);
  EXPECT_DOUBLE_EQ(plain->cycle.ranges[0].range_m, 1.234);
  EXPECT_DOUBLE_EQ(plain->cycle.ranges[1].range_m, 2.5);
  EXPECT_FALSE(plain->cycle.ranges[0].first_path_power_dbm.has_value());

  auto diag = ParseCsvLine(" 43, 1.2 ,2.4,-81.5,-79.0,-95.25,-80.5 ");
  ASSERT_TRUE(diag.ok()) << diag.status();
  EXPECT_DOUBLE_EQ(*diag->cycle.ranges[0].first_path_power_dbm, -81.5);
  EXPECT_DOUBLE_EQ(*diag->cycle.ranges[0].rx_power_dbm, -79.0);
  EXPECT_DOUBLE_EQ(*diag->cycle.ranges[1].first_path_power_dbm, -95.25);
  EXPECT_DOUBLE_EQ(*diag->cycle.ranges[1].rx_power_dbm, -80.5);
}

TEST(CsvLineTest, CommentsAndEmptyLinesAreIgnored) {
  for (const char* line : {"", "   ", "# seq,d1,d2"}) {
    auto p = ParseCsvLine(line);
    ASSERT_TRUE(p.ok()) << line;
    EXPECT_EQ(p->kind, LineKind::kIgnored) << line;
  }
}

TEST(CsvLineTest, ErrorsNameTheByteOffsetAndField) {
  struct Case {
    const char* line;
    const char* message;
  };
  const Case cases[] = {
      {"1,2", "byte 100: expected 3 fields"},
      {"1,2,3,4", "byte 100: expected 3 fields"},
      {"x,1,2", "byte 100: field 1 (sequence): not an unsigned integer: \"x\""},
      {"-1,1,2", "byte 100: field 1 (sequence): not an unsigned integer"},
      {"1,abc,2", "byte 100: field 2 (d1_m): not a number: \"abc\""},
      {"1,1.0,nan", "byte 100: field 3 (d2_m): must be finite"},
      {"1,inf,1", "byte 100: field 2 (d1_m): must be finite"},
      {"1,-0.5,1", "byte 100: field 2 (d1_m): must be in [0, 1000] m, got -0.5"},
      {"1,1e9,1", "byte 100: field 2 (d1_m): must be in [0, 1000] m"},
      {"1,1,2,-80,x,-80,-80", "byte 100: field 5 (rx1_dbm): not a number"},
      {"1,1,2,-80,-80,10,-80", "byte 100: field 6 (fp2_dbm): must be in [-200, 0] dBm, got 10"},
      {"1,\x01\x02,2", "byte 100: not a text line"},
  };
  for (const Case& c : cases) {
    auto p = ParseCsvLine(c.line, 100);
    ASSERT_FALSE(p.ok()) << c.line;
    EXPECT_THAT(std::string(p.status().message()), StartsWith(c.message)) << c.line;
  }
}

const std::vector<std::string> kAnchors = {"0C1B", "1151"};

TEST(PansLineTest, ParsesDistWithAndWithoutPos) {
  auto p = ParsePansLine("DIST,2,AN0,1151,0.00,0.30,0.00,2.57,AN1,0c1b,0.00,-0.30,0.00,2.31",
                         kAnchors);
  ASSERT_TRUE(p.ok()) << p.status();
  ASSERT_EQ(p->kind, LineKind::kCycle);
  ASSERT_EQ(p->cycle.ranges.size(), 2u);
  // Matched by id, case-insensitively, in the configured order.
  EXPECT_DOUBLE_EQ(p->cycle.ranges[0].range_m, 2.31);
  EXPECT_DOUBLE_EQ(p->cycle.ranges[1].range_m, 2.57);
  EXPECT_FALSE(p->cycle.sequence.has_value());
  EXPECT_FALSE(p->cycle.pos_x_m.has_value());

  auto pos = ParsePansLine(
      "dwm> DIST,3,AN0,1151,0,0.3,0,2.57,AN1,0C1B,0,-0.3,0,2.31,AN2,9999,1,1,0,4.0,"
      "POS,2.10,0.05,0.80,71",
      kAnchors);
  ASSERT_TRUE(pos.ok()) << pos.status();
  EXPECT_DOUBLE_EQ(pos->cycle.ranges[0].range_m, 2.31);
  EXPECT_DOUBLE_EQ(*pos->cycle.pos_x_m, 2.10);
  EXPECT_EQ(*pos->cycle.pos_quality, 71);
}

TEST(PansLineTest, ShellChatterIsIgnored) {
  for (const char* line : {"", "dwm> ", "lec", "DWM1001 TWR Real Time Location System",
                           "Help      :  ? or help", "dwm>"}) {
    auto p = ParsePansLine(line, kAnchors);
    ASSERT_TRUE(p.ok()) << line << ": " << p.status();
    EXPECT_EQ(p->kind, LineKind::kIgnored) << line;
  }
}

TEST(PansLineTest, ErrorsNameTheByteOffsetAndField) {
  struct Case {
    const char* line;
    const char* message;
  };
  const Case cases[] = {
      {"DIST,x", "byte 7: field 2 (count): not an anchor count"},
      {"DIST,2,AN0,1151,0,0,0,2.5", "byte 7: DIST with 2 anchors needs 14 fields"},
      {"DIST,2,AN0,1151,0,0,0,2.5,AN2,0C1B,0,0,0,2.5", "byte 7: field 9 (anchor label): expected AN1"},
      {"DIST,2,AN0,1151,0,0,0,2.5,AN1,0C1B,0,0,0,nan", "byte 7: field 14 (range): must be finite"},
      {"DIST,2,AN0,1151,0,0,0,2.5,AN1,0C1B,0,zz,0,2.5", "byte 7: field 12 (anchor position): not a number"},
      {"DIST,2,AN0,1151,0,0,0,2.5,AN1,7777,0,0,0,2.5", "byte 7: no range from configured anchor \"0C1B\""},
      {"DIST,1,AN0,1151,0,0,0,2.5,POS,1,2,3,101", "byte 7: field 13 (pos quality)"},
      {"DIST,1,AN0,1151,0,0,0,2.5,PQS,1,2,3,50", "byte 7: field 9 (POS): expected POS"},
      {"DI\xff\xfeST", "byte 7: not a text line"},
  };
  for (const Case& c : cases) {
    auto p = ParsePansLine(c.line, kAnchors, 7);
    ASSERT_FALSE(p.ok()) << c.line;
    EXPECT_THAT(std::string(p.status().message()), StartsWith(c.message)) << c.line;
  }
}

}  // namespace
}  // namespace tether::drivers
