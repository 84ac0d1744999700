#include "server/recording/recording.h"

#include <sstream>

#include "absl/strings/str_cat.h"
#include "google/protobuf/io/coded_stream.h"

namespace tether::recording {

// A record larger than this is treated as corruption (a recording holds small
// messages; the largest is a camera frame with embeddings).
constexpr uint32_t kMaxRecordBytes = 16 << 20;

absl::StatusOr<std::unique_ptr<RecordingWriter>> RecordingWriter::Open(const std::string& path) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) return absl::NotFoundError(absl::StrCat("recording: cannot open '", path, "' for writing"));
  return std::unique_ptr<RecordingWriter>(new RecordingWriter(path, std::move(out)));
}

RecordingWriter::RecordingWriter(std::string path, std::ofstream out)
    : path_(std::move(path)), out_(std::move(out)) {}

RecordingWriter::~RecordingWriter() { out_.flush(); }

absl::Status RecordingWriter::Write(const v1::LogRecord& record) {
  std::string bytes;
  {
    google::protobuf::io::StringOutputStream raw(&bytes);
    google::protobuf::io::CodedOutputStream coded(&raw);
    coded.WriteVarint32(static_cast<uint32_t>(record.ByteSizeLong()));
    if (!record.SerializeToCodedStream(&coded)) {
      return absl::InternalError("recording: cannot serialise a record");
    }
  }
  out_.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!out_) return absl::DataLossError(absl::StrCat("recording: write to '", path_, "' failed"));
  ++records_;
  return absl::OkStatus();
}

absl::Status RecordingWriter::Flush() {
  out_.flush();
  if (!out_) return absl::DataLossError(absl::StrCat("recording: flush of '", path_, "' failed"));
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<RecordingReader>> RecordingReader::Open(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("recording: cannot open '", path, "'"));
  std::ostringstream buffer;
  buffer << in.rdbuf();
  return std::unique_ptr<RecordingReader>(new RecordingReader(path, buffer.str()));
}

absl::StatusOr<std::optional<v1::LogRecord>> RecordingReader::Next() {
  if (offset_ >= data_.size()) return std::optional<v1::LogRecord>();
  const auto* begin = reinterpret_cast<const uint8_t*>(data_.data()) + offset_;
  const int available = static_cast<int>(std::min<uint64_t>(data_.size() - offset_, 1u << 30));
  google::protobuf::io::CodedInputStream coded(begin, available);
  uint32_t size = 0;
  if (!coded.ReadVarint32(&size)) {
    return absl::DataLossError(
        absl::StrCat(path_, ": byte ", offset_, ": truncated record length"));
  }
  const uint64_t header = static_cast<uint64_t>(coded.CurrentPosition());
  if (size > kMaxRecordBytes) {
    return absl::DataLossError(absl::StrCat(path_, ": byte ", offset_, ": record length ", size,
                                            " exceeds ", kMaxRecordBytes));
  }
  if (offset_ + header + size > data_.size()) {
    return absl::DataLossError(absl::StrCat(path_, ": byte ", offset_, ": truncated record (",
                                            size, " bytes announced, ",
                                            data_.size() - offset_ - header, " present)"));
  }
  v1::LogRecord record;
  if (!record.ParseFromArray(begin + header, static_cast<int>(size))) {
    return absl::DataLossError(absl::StrCat(path_, ": byte ", offset_, ": corrupt record"));
  }
  offset_ += header + size;
  return std::optional<v1::LogRecord>(std::move(record));
}

absl::StatusOr<std::vector<v1::LogRecord>> ReadAll(const std::string& path) {
  auto reader = RecordingReader::Open(path);
  if (!reader.ok()) return reader.status();
  std::vector<v1::LogRecord> out;
  while (true) {
    auto next = (*reader)->Next();
    if (!next.ok()) return next.status();
    if (!next->has_value()) break;
    out.push_back(std::move(**next));
  }
  return out;
}

}  // namespace tether::recording
