#pragma once
// A minimal streaming JSON writer for the command-line tools' output.
// Numbers are written locale-independently with 10 significant digits; NaN and
// infinities become null. Not thread-safe (one writer per output).

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace tether::tools {

class JsonWriter {
 public:
  JsonWriter& BeginObject();
  JsonWriter& EndObject();
  JsonWriter& BeginArray();
  JsonWriter& EndArray();
  // The key of the next member; only inside an object.
  JsonWriter& Key(std::string_view key);
  JsonWriter& Number(double value);
  JsonWriter& Int(int64_t value);
  JsonWriter& String(std::string_view value);
  JsonWriter& Bool(bool value);
  JsonWriter& Null();

  const std::string& str() const { return out_; }

 private:
  void BeforeValue();
  std::string out_;
  std::vector<int> counts_;  // members written so far, per open container
  bool after_key_ = false;
};

// `value` with `significant` significant digits, shortest form ("%g"-like), "C" locale.
std::string FormatNumber(double value, int significant = 10);

// A JSON string literal (quoted and escaped).
std::string JsonQuote(std::string_view value);

}  // namespace tether::tools
