#include "server/common/text.h"

#include <string>

#include "gtest/gtest.h"

namespace tether {
namespace {

// Every output must be valid UTF-8: walk it with the same decoder.
bool IsValidUtf8(const std::string& s) {
  for (size_t i = 0; i < s.size();) {
    const size_t n = Utf8SequenceLength(s, i);
    if (n == 0) return false;
    i += n;
  }
  return true;
}

TEST(Utf8SequenceLengthTest, DecodesAndRejectsAsRfc3629Says) {
  EXPECT_EQ(Utf8SequenceLength("a", 0), 1u);
  EXPECT_EQ(Utf8SequenceLength("\xC3\xA9", 0), 2u);          // é
  EXPECT_EQ(Utf8SequenceLength("\xE2\x82\xAC", 0), 3u);      // €
  EXPECT_EQ(Utf8SequenceLength("\xF0\x9F\x98\x80", 0), 4u);  // U+1F600
  EXPECT_EQ(Utf8SequenceLength("\xA9", 0), 0u);              // stray continuation
  EXPECT_EQ(Utf8SequenceLength("\xC0\xAF", 0), 0u);          // overlong '/'
  EXPECT_EQ(Utf8SequenceLength("\xE0\x80\xAF", 0), 0u);      // overlong, 3 bytes
  EXPECT_EQ(Utf8SequenceLength("\xED\xA0\x80", 0), 0u);      // surrogate U+D800
  EXPECT_EQ(Utf8SequenceLength("\xF4\x90\x80\x80", 0), 0u);  // U+110000
  EXPECT_EQ(Utf8SequenceLength("\xE2\x82", 0), 0u);          // truncated
}

TEST(QuoteForMessageTest, CutsAtCharacterBoundaries) {
  // 60 euro signs (180 bytes) after 0-3 ASCII bytes: a byte limit would cut
  // one in half at some offset; the character limit never does.
  for (int pad = 0; pad < 4; ++pad) {
    std::string text(pad, 'x');
    for (int i = 0; i < 60; ++i) text += "\xE2\x82\xAC";
    const std::string q = QuoteForMessage(text, 10);
    EXPECT_TRUE(IsValidUtf8(q)) << q;
    EXPECT_EQ(q.substr(q.size() - 4), "...\"");
  }
  EXPECT_EQ(QuoteForMessage("abc", 3), "\"abc\"");
  EXPECT_EQ(QuoteForMessage("abcd", 3), "\"abc...\"");
}

TEST(QuoteForMessageTest, EscapesWhatIsNotPrintableUtf8) {
  EXPECT_EQ(QuoteForMessage(std::string("a\xFF" "b\n\"\\", 6)), "\"a\\xFFb\\x0A\\\"\\\\\"");
  EXPECT_EQ(QuoteForMessage(std::string("\0", 1)), "\"\\x00\"");
  // Random bytes always come out valid.
  uint32_t state = 12345;
  for (int trial = 0; trial < 2000; ++trial) {
    std::string bytes;
    for (int i = 0; i < 24; ++i) {
      state = state * 1664525u + 1013904223u;
      bytes += static_cast<char>(state >> 24);
    }
    EXPECT_TRUE(IsValidUtf8(QuoteForMessage(bytes, 16))) << trial;
  }
}

}  // namespace
}  // namespace tether
