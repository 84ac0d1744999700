#pragma once
// Recording files: length-delimited tether.v1.LogRecord messages (see
// proto/tether/v1/recording.proto). Any protobuf runtime can read them.

#include <fstream>
#include <memory>
#include <optional>
#include <vector>
#include <string>

#include "absl/status/statusor.h"
#include "google/protobuf/io/zero_copy_stream_impl.h"
#include "tether/v1/recording.pb.h"

namespace tether::recording {

// Appends records to a file. Not thread-safe: one writer thread.
class RecordingWriter {
 public:
  static absl::StatusOr<std::unique_ptr<RecordingWriter>> Open(const std::string& path);
  ~RecordingWriter();

  absl::Status Write(const v1::LogRecord& record);
  // Pushes buffered records to the operating system.
  absl::Status Flush();
  uint64_t records() const { return records_; }

 private:
  RecordingWriter(std::string path, std::ofstream out);
  std::string path_;
  std::ofstream out_;
  uint64_t records_ = 0;
};

// Reads records in order. A truncated or corrupt record is an error naming its
// byte offset. Not thread-safe.
class RecordingReader {
 public:
  static absl::StatusOr<std::unique_ptr<RecordingReader>> Open(const std::string& path);

  // Next record, or std::nullopt at a clean end of file.
  absl::StatusOr<std::optional<v1::LogRecord>> Next();
  uint64_t offset() const { return offset_; }

 private:
  RecordingReader(std::string path, std::string data) : path_(std::move(path)), data_(std::move(data)) {}
  std::string path_;
  std::string data_;
  uint64_t offset_ = 0;
};

// Every record of a file, or the first error.
absl::StatusOr<std::vector<v1::LogRecord>> ReadAll(const std::string& path);

}  // namespace tether::recording
