#include "server/recording/recording.h"

#include <cstdio>
#include <fstream>

#include "gtest/gtest.h"

namespace tether::recording {
namespace {

std::string TempPath(const std::string& name) {
  return ::testing::TempDir() + "/" + name;
}

v1::LogRecord Uwb(uint64_t seq, double d1, double d2) {
  v1::LogRecord r;
  r.mutable_time()->set_seconds(static_cast<int64_t>(seq));
  auto* u = r.mutable_uwb();
  u->set_sequence(seq);
  u->add_ranges()->set_range_m(d1);
  u->add_ranges()->set_range_m(d2);
  return r;
}

TEST(RecordingTest, RoundTripsRecordsInOrder) {
  const std::string path = TempPath("roundtrip.tlog");
  {
    auto writer = RecordingWriter::Open(path);
    ASSERT_TRUE(writer.ok());
    for (uint64_t i = 0; i < 100; ++i) ASSERT_TRUE((*writer)->Write(Uwb(i, 1.0 + i, 2.0)).ok());
    ASSERT_TRUE((*writer)->Flush().ok());
  }
  auto records = ReadAll(path);
  ASSERT_TRUE(records.ok()) << records.status();
  ASSERT_EQ(records->size(), 100u);
  for (uint64_t i = 0; i < 100; ++i) {
    EXPECT_EQ((*records)[i].uwb().sequence(), i);
    EXPECT_DOUBLE_EQ((*records)[i].uwb().ranges(0).range_m(), 1.0 + i);
  }
}

TEST(RecordingTest, TruncatedFileNamesTheByteOffset) {
  const std::string path = TempPath("truncated.tlog");
  {
    auto writer = RecordingWriter::Open(path);
    ASSERT_TRUE(writer.ok());
    ASSERT_TRUE((*writer)->Write(Uwb(1, 1, 2)).ok());
    ASSERT_TRUE((*writer)->Write(Uwb(2, 1, 2)).ok());
  }
  std::ifstream in(path, std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const size_t first = bytes.size() / 2;
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size() - 3));
  out.close();
  auto reader = RecordingReader::Open(path);
  ASSERT_TRUE(reader.ok());
  auto r1 = (*reader)->Next();
  ASSERT_TRUE(r1.ok());
  ASSERT_TRUE(r1->has_value());
  auto r2 = (*reader)->Next();
  ASSERT_FALSE(r2.ok());
  EXPECT_EQ(r2.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_NE(r2.status().message().find("byte " + std::to_string(first)), std::string::npos)
      << r2.status();
}

TEST(RecordingTest, GarbageIsAnErrorNotACrash) {
  const std::string path = TempPath("garbage.tlog");
  std::ofstream out(path, std::ios::binary);
  const char garbage[] = "\xff\xff\xff\xff\xff\xff\xff\x01not a record";
  out.write(garbage, sizeof(garbage) - 1);
  out.close();
  auto records = ReadAll(path);
  EXPECT_FALSE(records.ok());
  EXPECT_NE(records.status().message().find("byte 0"), std::string::npos) << records.status();
}

TEST(RecordingTest, MissingFileIsNotFound) {
  EXPECT_EQ(ReadAll("/nonexistent/x.tlog").status().code(), absl::StatusCode::kNotFound);
}

}  // namespace
}  // namespace tether::recording
