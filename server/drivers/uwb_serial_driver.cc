#include "server/drivers/uwb_serial_driver.h"

#include <algorithm>
#include <cstdio>
#include <utility>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "server/drivers/serial_port.h"

namespace tether::drivers {
namespace {

constexpr absl::Duration kRateWindow = absl::Seconds(2);
constexpr absl::Duration kReadSlice = absl::Milliseconds(50);

}  // namespace

const char* StateName(UwbDriverHealth::State state) {
  switch (state) {
    case UwbDriverHealth::State::kStreaming: return "streaming";
    case UwbDriverHealth::State::kDegraded: return "degraded";
    case UwbDriverHealth::State::kDisconnected: return "disconnected";
  }
  return "?";
}

UwbSerialDriver::UwbSerialDriver(UwbSerialOptions options, ClockInterface* clock,
                                 Callback on_cycle)
    : options_(std::move(options)),
      clock_(clock),
      on_cycle_(std::move(on_cycle)),
      framer_(options_.max_line_bytes) {}

UwbSerialDriver::~UwbSerialDriver() { Stop(); }

void UwbSerialDriver::Start() { thread_ = std::thread([this] { Run(); }); }

void UwbSerialDriver::Stop() {
  if (!stop_.HasBeenNotified()) stop_.Notify();
  if (thread_.joinable()) thread_.join();
}

UwbDriverHealth UwbSerialDriver::Health() const {
  absl::MutexLock lock(&mu_);
  UwbDriverHealth h = health_;
  const absl::Time now = clock_->Now();
  // Cycles per second between the oldest and newest cycle of the window.
  const auto first = std::find_if(recent_.begin(), recent_.end(),
                                  [&](absl::Time t) { return now - t <= kRateWindow; });
  const auto fresh = std::distance(first, recent_.end());
  if (fresh >= 2 && recent_.back() > *first) {
    h.rate_hz = static_cast<double>(fresh - 1) / absl::ToDoubleSeconds(recent_.back() - *first);
  }
  if (h.state != UwbDriverHealth::State::kDisconnected) {
    const bool stalled = !h.last_cycle_time || now - *h.last_cycle_time > options_.stall_timeout;
    h.state = stalled ? UwbDriverHealth::State::kDegraded : UwbDriverHealth::State::kStreaming;
  }
  return h;
}

bool UwbSerialDriver::Sleep(absl::Duration d) { return !stop_.WaitForNotificationWithTimeout(d); }

void UwbSerialDriver::NoteError(const std::string& error, bool parse_error) {
  absl::MutexLock lock(&mu_);
  if (parse_error) ++health_.parse_errors;
  health_.last_error = error;
}

void UwbSerialDriver::Run() {
  absl::Duration backoff = options_.backoff_initial;
  while (!stop_.HasBeenNotified()) {
    auto port = SerialPort::Open(options_.device, options_.baud);
    if (!port.ok()) {
      NoteError(std::string(port.status().message()), false);
      if (!Sleep(backoff)) break;
      backoff = std::min(backoff * 2, options_.backoff_max);
      continue;
    }
    {
      absl::MutexLock lock(&mu_);
      ++health_.connects;
      health_.state = UwbDriverHealth::State::kDegraded;  // until the first cycle
    }
    framer_.Reset();
    last_sequence_.reset();
    Serve(**port);
    {
      absl::MutexLock lock(&mu_);
      health_.state = UwbDriverHealth::State::kDisconnected;
      ++health_.disconnects;
    }
    backoff = options_.backoff_initial;  // it was there: try again soon
    if (!Sleep(backoff)) break;
  }
  absl::MutexLock lock(&mu_);
  health_.state = UwbDriverHealth::State::kDisconnected;
}

bool UwbSerialDriver::EnterPansShell(SerialPort& port) {
  // PANS: two carriage returns within a second switch the UART from its
  // binary API to the shell, which answers with a "dwm> " prompt.
  for (int attempt = 0; attempt < 3 && !stop_.HasBeenNotified(); ++attempt) {
    if (!port.Write("\r").ok() || !Sleep(absl::Milliseconds(100)) || !port.Write("\r").ok()) {
      return false;
    }
    std::string seen;
    const absl::Time deadline = clock_->Now() + absl::Seconds(1);
    while (clock_->Now() < deadline) {
      if (!port.Read(kReadSlice, &seen).ok()) return false;
      if (absl::StrContains(seen, "dwm>")) {
        return port.Write("lec\r").ok();
      }
      // Already streaming (a previous session left `lec` running).
      if (absl::StrContains(seen, "DIST,")) {
        std::vector<LineFramer::Line> lines;
        framer_.Push(seen, &lines);
        for (const auto& line : lines) HandleLine(line, clock_->Now());
        return true;
      }
    }
  }
  NoteError(absl::StrCat(options_.device, ": no PANS shell prompt after 3 tries"), false);
  return false;
}

void UwbSerialDriver::Serve(SerialPort& port) {
  if (options_.protocol == UwbProtocol::kPans && !EnterPansShell(port)) return;
  absl::Time last_kick = clock_->Now();
  std::string bytes;
  std::vector<LineFramer::Line> lines;
  while (!stop_.HasBeenNotified()) {
    bytes.clear();
    const absl::Status read = port.Read(kReadSlice, &bytes);
    if (!read.ok()) {
      NoteError(std::string(read.message()), false);
      return;
    }
    const absl::Time receipt = clock_->Now();
    lines.clear();
    framer_.Push(bytes, &lines);
    for (const auto& line : lines) HandleLine(line, receipt);
    {
      absl::MutexLock lock(&mu_);
      health_.overlong_lines = framer_.overlong_lines();
    }
    // A PANS board that stopped streaming (reset, someone typed): restart lec.
    if (options_.protocol == UwbProtocol::kPans) {
      std::optional<absl::Time> last;
      {
        absl::MutexLock lock(&mu_);
        last = health_.last_cycle_time;
      }
      const absl::Time quiet_since = last ? std::max(*last, last_kick) : last_kick;
      if (receipt - quiet_since > options_.stall_timeout * 2) {
        last_kick = receipt;
        if (!EnterPansShell(port)) return;
      }
    }
  }
}

void UwbSerialDriver::HandleLine(const LineFramer::Line& line, absl::Time receipt) {
  absl::StatusOr<ParsedLine> parsed =
      options_.protocol == UwbProtocol::kCsv
          ? ParseCsvLine(line.text, line.offset)
          : ParsePansLine(line.text, options_.anchor_ids, line.offset);
  if (!parsed.ok()) {
    NoteError(std::string(parsed.status().message()), true);
    return;
  }
  if (parsed->kind == LineKind::kIgnored) {
    absl::MutexLock lock(&mu_);
    ++health_.ignored_lines;
    return;
  }
  const ParsedCycle& cycle = parsed->cycle;
  UwbRanging ranging;
  ranging.capture_time = receipt - options_.latency;
  ranging.sensor_id = options_.sensor_id;
  ranging.sequence = cycle.sequence ? *cycle.sequence : ++pans_cycles_;
  for (const ParsedRange& r : cycle.ranges) {
    models::UwbRange range;
    range.range_m = r.range_m;
    range.diagnostics.first_path_power_dbm = r.first_path_power_dbm;
    range.diagnostics.rx_power_dbm = r.rx_power_dbm;
    ranging.ranges.push_back(range);
  }
  uint64_t gap = 0;
  if (cycle.sequence) {
    if (last_sequence_ && *cycle.sequence > *last_sequence_ + 1) {
      gap = *cycle.sequence - *last_sequence_ - 1;
    }
    last_sequence_ = cycle.sequence;
  }
  {
    absl::MutexLock lock(&mu_);
    ++health_.cycles;
    health_.sequence_gaps += gap;
    health_.last_cycle_time = ranging.capture_time;
    health_.state = UwbDriverHealth::State::kStreaming;
    recent_.push_back(receipt);
    const absl::Time cutoff = receipt - kRateWindow;
    recent_.erase(recent_.begin(),
                  std::find_if(recent_.begin(), recent_.end(),
                               [&](absl::Time t) { return t >= cutoff; }));
  }
  on_cycle_(std::move(ranging));
}

}  // namespace tether::drivers
