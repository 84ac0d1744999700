#pragma once
// Quoting untrusted text (a client's request field, a line of a file) into an
// error message. gRPC requires status messages to be UTF-8, and a log line
// should not carry control bytes, so the quote is cut at a character boundary
// and anything that is not printable UTF-8 is escaped.

#include <cstddef>
#include <string>

#include "absl/strings/string_view.h"

namespace tether {

// `text` in double quotes, at most `max_chars` characters of it (then "...");
// invalid UTF-8 bytes and control characters become \xNN, quotes and
// backslashes are escaped. The result is always valid UTF-8.
std::string QuoteForMessage(absl::string_view text, size_t max_chars = 80);

// Length of the valid UTF-8 sequence starting at text[i] (1-4), or 0 when the
// byte there does not start one (stray continuation byte, overlong form,
// surrogate, beyond U+10FFFF, truncated).
size_t Utf8SequenceLength(absl::string_view text, size_t i);

}  // namespace tether
