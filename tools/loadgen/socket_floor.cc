// tether_socket_floor: what the machine itself allows a pose fan-out, without
// gRPC. It repeats StreamTargetPose's traffic with bare sockets between two
// processes, so that the load generator's figures can be set against the
// floor of the same syscalls on the same cores:
//
//   tether_socket_floor --connections 100 --transport unix --duration_s 20
//   tether_socket_floor --connections 1000 --transport tcp --ack_bytes 0
//
// The writer (this process) stamps a message of --message_bytes (a TargetPose
// with its HTTP/2 and gRPC framing is 294 bytes) with CLOCK_MONOTONIC at
// --rate_hz, on a thread that sleeps to absolute times as tetherd's engine
// does, and wakes --writer_threads threads that claim the connections from an
// atomic cursor and send() the message on each (tetherd's fan-out; 0: the
// ticking thread sends them itself). The reader (a forked child) polls every
// connection with epoll on --reader_threads threads, takes each message,
// records now - stamp, and answers --ack_bytes (26: the two HTTP/2
// WINDOW_UPDATE frames gRPC 1.51's client sends back for every message it
// reads); one thread of the writer reads those answers from its own epoll, as
// gRPC's poller does. Nothing else: no HTTP/2 framing, no protobuf, no
// completion hand-offs. Both sockets are non-blocking; a send that would
// block is counted as a skip (the writer moves on, as tetherd does).
//
// Reported over [warm-up end, + duration_s]: latency stamp -> receipt
// (p50/p99/max over every message and connection), per message the first
// receipt and the spread (last minus first), skipped sends, and each
// process's CPU (CLOCK_PROCESS_CPUTIME_ID) as a percentage of one core.
// Exit status: 0, or 1 on an error or a failed --check.

#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <sys/epoll.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <string>
#include <thread>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/synchronization/mutex.h"
#include "tools/loadgen/stats.h"

ABSL_FLAG(int, connections, 100, "connections, one reader each");
ABSL_FLAG(std::string, transport, "unix", "'unix' (socketpair) or 'tcp' (loopback, TCP_NODELAY)");
ABSL_FLAG(double, rate_hz, 100, "messages a second on every connection");
ABSL_FLAG(int, message_bytes, 294, "bytes a message (>= 16: sequence and stamp)");
ABSL_FLAG(int, ack_bytes, 26, "bytes the reader sends back for each message (0 = none)");
ABSL_FLAG(int, writer_threads, 3, "threads that send (0 = the ticking thread sends)");
ABSL_FLAG(int, reader_threads, 1,
          "reader threads, each with its own epoll and share of the connections");
ABSL_FLAG(double, warmup_s, 1, "time before measuring [s]");
ABSL_FLAG(double, duration_s, 10, "measurement window [s]");
ABSL_FLAG(std::string, json, "", "also write the results as JSON to this file ('-' = stdout)");
ABSL_FLAG(bool, check, false,
          "exit 1 unless every connection received messages at half the rate or more and the "
          "figures are sane (smoke test)");

namespace {

using tether::loadgen::JsonNumber;
using tether::loadgen::Quantile;

int64_t MonoNs() {
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return int64_t{ts.tv_sec} * 1'000'000'000 + ts.tv_nsec;
}

int64_t ProcessCpuNs() {
  timespec ts;
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return int64_t{ts.tv_sec} * 1'000'000'000 + ts.tv_nsec;
}

void SleepUntil(int64_t t_ns) {
  timespec ts{static_cast<time_t>(t_ns / 1'000'000'000), static_cast<long>(t_ns % 1'000'000'000)};
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
  }
}

bool Fail(const char* what) {
  std::fprintf(stderr, "tether_socket_floor: %s: %s\n", what, std::strerror(errno));
  return false;
}

bool SetNonBlocking(int fd) {
  const int flags = fcntl(fd, F_GETFL);
  return flags >= 0 && fcntl(fd, F_SETFL, flags | O_NONBLOCK) == 0;
}

// n connected pairs: writer ends in *w, reader ends in *r.
bool Connect(const std::string& transport, int n, std::vector<int>* w, std::vector<int>* r) {
  if (transport == "unix") {
    for (int i = 0; i < n; ++i) {
      int sv[2];
      if (socketpair(AF_UNIX, SOCK_STREAM, 0, sv) != 0) return Fail("socketpair");
      w->push_back(sv[0]);
      r->push_back(sv[1]);
    }
  } else {
    const int listener = socket(AF_INET, SOCK_STREAM, 0);
    if (listener < 0) return Fail("socket");
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t len = sizeof(addr);
    if (bind(listener, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 ||
        listen(listener, 4096) != 0 ||
        getsockname(listener, reinterpret_cast<sockaddr*>(&addr), &len) != 0) {
      return Fail("listen on 127.0.0.1");
    }
    const int one = 1;
    for (int i = 0; i < n; ++i) {
      const int c = socket(AF_INET, SOCK_STREAM, 0);
      if (c < 0 || connect(c, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) {
        return Fail("connect");
      }
      const int s = accept(listener, nullptr, nullptr);
      if (s < 0) return Fail("accept");
      setsockopt(c, IPPROTO_TCP, TCP_NODELAY, &one, sizeof(one));
      setsockopt(s, IPPROTO_TCP, TCP_NODELAY, &one, sizeof(one));
      w->push_back(s);
      r->push_back(c);
    }
    close(listener);
  }
  for (int fd : *w) {
    if (!SetNonBlocking(fd)) return Fail("O_NONBLOCK");
  }
  for (int fd : *r) {
    if (!SetNonBlocking(fd)) return Fail("O_NONBLOCK");
  }
  return true;
}

// One receipt: the message's sequence number and its latency.
struct Receipt {
  uint32_t seq;
  float latency_us;
};

// The reader child's summary, sent to the writer over a pipe.
struct ReaderReport {
  int64_t messages = 0;  // in the window
  int64_t cpu_ns = 0;    // over the window
  int64_t window_ns = 0;
  int64_t min_per_connection = 0;  // fewest messages one connection got in the window
  float p50_us = NAN, p99_us = NAN, max_us = NAN;
  float first_p50_us = NAN, first_p99_us = NAN;
  float spread_p50_us = NAN, spread_p99_us = NAN;
  int64_t ack_skips = 0;  // answers that would have blocked
};

// The child: reads until `stop_ns`, counts what was stamped in the window.
ReaderReport RunReader(const std::vector<int>& fds, int threads, int message_bytes, int ack_bytes,
                       int64_t window_start_ns, int64_t stop_ns) {
  struct Conn {
    int fd;
    std::vector<char> buf;
    size_t have = 0;
    int64_t in_window = 0;
  };
  std::vector<Conn> conns(fds.size());
  for (size_t i = 0; i < fds.size(); ++i) {
    conns[i].fd = fds[i];
    conns[i].buf.resize(message_bytes);
  }
  std::vector<std::vector<Receipt>> receipts(threads);
  std::vector<int64_t> ack_skips(threads, 0);
  const std::vector<char> ack(std::max(ack_bytes, 1), 0);
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t) {
    pool.emplace_back([&, t] {
      const int ep = epoll_create1(0);
      for (size_t i = t; i < conns.size(); i += threads) {
        epoll_event ev{};
        ev.events = EPOLLIN;
        ev.data.u64 = i;
        epoll_ctl(ep, EPOLL_CTL_ADD, conns[i].fd, &ev);
      }
      std::vector<epoll_event> events(256);
      while (MonoNs() < stop_ns) {
        const int n = epoll_wait(ep, events.data(), static_cast<int>(events.size()), 50);
        for (int e = 0; e < n; ++e) {
          Conn& c = conns[events[e].data.u64];
          for (;;) {
            const ssize_t got = recv(c.fd, c.buf.data() + c.have, c.buf.size() - c.have, 0);
            if (got <= 0) break;  // EAGAIN (or the writer gone): back to epoll
            c.have += static_cast<size_t>(got);
            if (c.have < c.buf.size()) continue;
            c.have = 0;
            const int64_t now = MonoNs();
            uint64_t seq;
            int64_t stamp;
            std::memcpy(&seq, c.buf.data(), sizeof(seq));
            std::memcpy(&stamp, c.buf.data() + 8, sizeof(stamp));
            if (ack_bytes > 0 && send(c.fd, ack.data(), ack_bytes, MSG_NOSIGNAL) != ack_bytes) {
              ++ack_skips[t];
            }
            if (stamp >= window_start_ns && stamp < stop_ns - 200'000'000) {
              receipts[t].push_back({static_cast<uint32_t>(seq), (now - stamp) / 1e3f});
              ++c.in_window;
            }
          }
        }
      }
      close(ep);
    });
  }
  // The window's CPU: sampled at its start and end by this thread.
  SleepUntil(window_start_ns);
  const int64_t cpu0 = ProcessCpuNs();
  SleepUntil(stop_ns - 200'000'000);
  const int64_t cpu1 = ProcessCpuNs();
  for (std::thread& th : pool) th.join();

  ReaderReport rep;
  rep.cpu_ns = cpu1 - cpu0;
  rep.window_ns = stop_ns - 200'000'000 - window_start_ns;
  std::vector<float> lat;
  std::vector<std::pair<uint32_t, float>> by_seq;
  for (int t = 0; t < threads; ++t) {
    rep.ack_skips += ack_skips[t];
    for (const Receipt& r : receipts[t]) {
      lat.push_back(r.latency_us);
      by_seq.emplace_back(r.seq, r.latency_us);
    }
  }
  rep.messages = static_cast<int64_t>(lat.size());
  rep.min_per_connection = conns.empty() ? 0 : conns[0].in_window;
  for (const Conn& c : conns)
    rep.min_per_connection = std::min(rep.min_per_connection, c.in_window);
  rep.p50_us = Quantile(&lat, 0.50);
  rep.p99_us = Quantile(&lat, 0.99);
  rep.max_us = lat.empty() ? NAN : *std::max_element(lat.begin(), lat.end());
  // Per message over the connections that got it: the first receipt, and
  // the spread to the last.
  std::sort(by_seq.begin(), by_seq.end());
  std::vector<float> first, spread;
  for (size_t i = 0; i < by_seq.size();) {
    size_t j = i;
    float lo = by_seq[i].second, hi = lo;
    for (; j < by_seq.size() && by_seq[j].first == by_seq[i].first; ++j) {
      lo = std::min(lo, by_seq[j].second);
      hi = std::max(hi, by_seq[j].second);
    }
    first.push_back(lo);
    spread.push_back(hi - lo);
    i = j;
  }
  rep.first_p50_us = Quantile(&first, 0.50);
  rep.first_p99_us = Quantile(&first, 0.99);
  rep.spread_p50_us = Quantile(&spread, 0.50);
  rep.spread_p99_us = Quantile(&spread, 0.99);
  return rep;
}

}  // namespace

int main(int argc, char** argv) {
  absl::SetProgramUsageMessage(
      "the machine's floor for a pose fan-out, bare sockets between two processes: "
      "tether_socket_floor --connections N [--transport unix|tcp] [--duration_s S] [--json FILE]");
  absl::ParseCommandLine(argc, argv);
  const int n = absl::GetFlag(FLAGS_connections);
  const std::string transport = absl::GetFlag(FLAGS_transport);
  const double rate_hz = absl::GetFlag(FLAGS_rate_hz);
  const int message_bytes = absl::GetFlag(FLAGS_message_bytes);
  const int ack_bytes = absl::GetFlag(FLAGS_ack_bytes);
  const int writer_threads = absl::GetFlag(FLAGS_writer_threads);
  const int reader_threads = absl::GetFlag(FLAGS_reader_threads);
  const double warmup_s = absl::GetFlag(FLAGS_warmup_s);
  const double duration_s = absl::GetFlag(FLAGS_duration_s);
  if (n < 1 || (transport != "unix" && transport != "tcp") || !(rate_hz > 0 && rate_hz <= 10000) ||
      message_bytes < 16 || ack_bytes < 0 || writer_threads < 0 || reader_threads < 1 ||
      warmup_s < 0 || !(duration_s > 0)) {
    std::fprintf(stderr,
                 "tether_socket_floor: need --connections >= 1, --transport unix|tcp, 0 < "
                 "--rate_hz <= 10000, --message_bytes >= 16, --ack_bytes >= 0, --writer_threads "
                 ">= 0, --reader_threads >= 1, --duration_s > 0\n");
    return 1;
  }
  // Both ends of every connection are open here until the fork.
  rlimit lim;
  if (getrlimit(RLIMIT_NOFILE, &lim) == 0 && lim.rlim_cur < lim.rlim_max) {
    lim.rlim_cur = lim.rlim_max;
    setrlimit(RLIMIT_NOFILE, &lim);
  }
  std::vector<int> wfds, rfds;
  if (!Connect(transport, n, &wfds, &rfds)) return 1;
  int report_pipe[2];
  if (pipe(report_pipe) != 0) return Fail("pipe"), 1;

  const int64_t start_ns = MonoNs() + 100'000'000;  // both processes count from here
  const int64_t window_start_ns = start_ns + static_cast<int64_t>(warmup_s * 1e9);
  const int64_t window_end_ns = window_start_ns + static_cast<int64_t>(duration_s * 1e9);
  // The reader runs 0.2 s past the window so that its last messages arrive.
  const int64_t reader_stop_ns = window_end_ns + 200'000'000;

  const pid_t child = fork();
  if (child < 0) return Fail("fork"), 1;
  if (child == 0) {
    for (int fd : wfds) close(fd);
    close(report_pipe[0]);
    const ReaderReport rep =
        RunReader(rfds, reader_threads, message_bytes, ack_bytes, window_start_ns, reader_stop_ns);
    const ssize_t wrote = write(report_pipe[1], &rep, sizeof(rep));
    _exit(wrote == static_cast<ssize_t>(sizeof(rep)) ? 0 : 1);
  }
  for (int fd : rfds) close(fd);
  close(report_pipe[1]);

  // The answers' reader (gRPC's poller in tetherd).
  std::atomic<bool> stop{false};
  std::atomic<int64_t> acks{0};
  std::thread ack_reader([&] {
    const int ep = epoll_create1(0);
    for (int fd : wfds) {
      epoll_event ev{};
      ev.events = EPOLLIN;
      ev.data.fd = fd;
      epoll_ctl(ep, EPOLL_CTL_ADD, fd, &ev);
    }
    std::vector<epoll_event> events(256);
    char buf[4096];
    while (!stop.load(std::memory_order_relaxed)) {
      const int k = epoll_wait(ep, events.data(), static_cast<int>(events.size()), 50);
      for (int e = 0; e < k; ++e) {
        ssize_t got;
        while ((got = recv(events[e].data.fd, buf, sizeof(buf), 0)) > 0) {
          acks.fetch_add(got, std::memory_order_relaxed);
        }
      }
    }
    close(ep);
  });

  // The fan-out: the ticking thread publishes (seq, stamp) and wakes the
  // senders, which claim connections from the walk's cursor. One walk at a
  // time: the next tick waits until every connection of this one is sent (at
  // 100 Hz they are long done).
  absl::Mutex mu;
  absl::CondVar published_cv;
  uint64_t published = 0;  // guarded by mu; UINT64_MAX = stop
  struct Walk {
    uint64_t seq = 0;
    int64_t stamp = 0;
    std::atomic<size_t> next{0};
  };
  Walk walk;
  walk.next.store(wfds.size());  // nothing to send before the first tick
  int senders_busy = 0;          // guarded by mu
  std::atomic<int64_t> skips{0}, window_skips{0};
  auto send_claimed = [&](uint64_t seq, int64_t stamp) {
    std::vector<char> m(message_bytes, 0);
    std::memcpy(m.data(), &seq, 8);
    std::memcpy(m.data() + 8, &stamp, 8);
    for (size_t i = walk.next.fetch_add(1); i < wfds.size(); i = walk.next.fetch_add(1)) {
      if (send(wfds[i], m.data(), m.size(), MSG_NOSIGNAL) != static_cast<ssize_t>(m.size())) {
        skips.fetch_add(1);
        if (stamp >= window_start_ns && stamp < window_end_ns) window_skips.fetch_add(1);
      }
    }
  };
  std::vector<std::thread> senders;
  for (int t = 0; t < writer_threads; ++t) {
    senders.emplace_back([&] {
      uint64_t seen = 0;
      for (;;) {
        uint64_t seq;
        int64_t stamp;
        {
          absl::MutexLock lock(&mu);
          while (published == seen) published_cv.Wait(&mu);
          seen = published;
          if (seen == UINT64_MAX) return;
          seq = walk.seq;
          stamp = walk.stamp;
          ++senders_busy;
        }
        send_claimed(seq, stamp);
        absl::MutexLock lock(&mu);
        --senders_busy;
      }
    });
  }
  const int64_t period_ns = static_cast<int64_t>(1e9 / rate_hz);
  int64_t cpu0 = 0;
  bool cpu0_taken = false;
  uint64_t seq = 0;
  for (int64_t t = start_ns; t < window_end_ns; t += period_ns) {
    SleepUntil(t);
    if (!cpu0_taken && t >= window_start_ns) {
      cpu0 = ProcessCpuNs();
      cpu0_taken = true;
    }
    int64_t stamp;
    for (;;) {
      {
        absl::MutexLock lock(&mu);
        if (senders_busy == 0 && walk.next.load() >= wfds.size()) {
          stamp = MonoNs();
          walk.seq = ++seq;
          walk.stamp = stamp;
          walk.next.store(0);
          published = seq;
          break;
        }
      }
      std::this_thread::yield();  // the previous walk is still being sent
    }
    if (writer_threads == 0) {
      send_claimed(seq, stamp);
    } else {
      published_cv.SignalAll();
    }
  }
  const int64_t cpu1 = ProcessCpuNs();
  // The last walk goes out before the senders are told to stop.
  for (;;) {
    {
      absl::MutexLock lock(&mu);
      if (senders_busy == 0 && walk.next.load() >= wfds.size()) {
        published = UINT64_MAX;
        break;
      }
    }
    std::this_thread::yield();
  }
  published_cv.SignalAll();
  for (std::thread& th : senders) th.join();

  ReaderReport rep;
  const ssize_t got = read(report_pipe[0], &rep, sizeof(rep));
  int status = 0;
  waitpid(child, &status, 0);
  stop = true;
  ack_reader.join();
  for (int fd : wfds) close(fd);
  if (got != static_cast<ssize_t>(sizeof(rep)) || !WIFEXITED(status) || WEXITSTATUS(status) != 0) {
    std::fprintf(stderr, "tether_socket_floor: the reader process failed\n");
    return 1;
  }

  const double window_s = duration_s;
  const double writer_cpu = 100.0 * (cpu1 - cpu0) / 1e9 / window_s;
  const double reader_cpu = 100.0 * rep.cpu_ns / static_cast<double>(rep.window_ns);
  const double min_rate = rep.min_per_connection / window_s;
  std::printf(
      "socket floor: %d %s connections, %.0f Hz, %d-byte messages, %d-byte answers, %d writer "
      "threads, %d reader threads, %.0f s\n"
      "  latency stamp -> receipt p50 / p99 / max: %.3f / %.3f / %.3f ms (%lld receipts, slowest "
      "connection %.2f Hz)\n"
      "  first receipt p50 / p99: %.3f / %.3f ms; spread p50 / p99: %.3f / %.3f ms\n"
      "  skipped sends: %lld in the window (%lld in all); answers that would block: %lld\n"
      "  CPU: writer %.1f %%, reader %.1f %% of one core\n",
      n, transport.c_str(), rate_hz, message_bytes, ack_bytes, writer_threads, reader_threads,
      window_s, rep.p50_us / 1e3, rep.p99_us / 1e3, rep.max_us / 1e3,
      static_cast<long long>(rep.messages), min_rate, rep.first_p50_us / 1e3,
      rep.first_p99_us / 1e3, rep.spread_p50_us / 1e3, rep.spread_p99_us / 1e3,
      static_cast<long long>(window_skips.load()), static_cast<long long>(skips.load()),
      static_cast<long long>(rep.ack_skips), writer_cpu, reader_cpu);

  const std::string json_path = absl::GetFlag(FLAGS_json);
  if (!json_path.empty()) {
    const std::string json =
        "{\"connections\": " + std::to_string(n) + ", \"transport\": \"" + transport +
        "\", \"rate_hz\": " + JsonNumber(rate_hz) +
        ", \"message_bytes\": " + std::to_string(message_bytes) +
        ", \"ack_bytes\": " + std::to_string(ack_bytes) +
        ", \"writer_threads\": " + std::to_string(writer_threads) +
        ", \"reader_threads\": " + std::to_string(reader_threads) +
        ", \"duration_s\": " + JsonNumber(window_s) +
        ", \"receipts\": " + std::to_string(rep.messages) +
        ", \"min_rate_hz\": " + JsonNumber(min_rate) +
        ", \"latency_ms\": {\"p50\": " + JsonNumber(rep.p50_us / 1e3) +
        ", \"p99\": " + JsonNumber(rep.p99_us / 1e3) +
        ", \"max\": " + JsonNumber(rep.max_us / 1e3) + "}" +
        ", \"first_receipt_ms\": {\"p50\": " + JsonNumber(rep.first_p50_us / 1e3) +
        ", \"p99\": " + JsonNumber(rep.first_p99_us / 1e3) + "}" +
        ", \"spread_ms\": {\"p50\": " + JsonNumber(rep.spread_p50_us / 1e3) +
        ", \"p99\": " + JsonNumber(rep.spread_p99_us / 1e3) + "}" +
        ", \"skipped_sends\": " + std::to_string(window_skips.load()) +
        ", \"writer_cpu_percent\": " + JsonNumber(writer_cpu) +
        ", \"reader_cpu_percent\": " + JsonNumber(reader_cpu) + "}\n";
    if (json_path == "-") {
      std::fputs(json.c_str(), stdout);
    } else {
      FILE* f = std::fopen(json_path.c_str(), "w");
      if (f == nullptr) return Fail(json_path.c_str()), 1;
      std::fputs(json.c_str(), f);
      std::fclose(f);
    }
  }

  if (absl::GetFlag(FLAGS_check)) {
    const bool sane = rep.messages > 0 && std::isfinite(rep.p99_us) && rep.p50_us >= 0 &&
                      rep.p99_us >= rep.p50_us && rep.max_us >= rep.p99_us &&
                      min_rate >= rate_hz / 2 && writer_cpu >= 0 && reader_cpu >= 0 &&
                      (ack_bytes == 0 || acks.load() > 0);
    if (!sane) {
      std::fprintf(stderr, "tether_socket_floor: --check failed\n");
      return 1;
    }
  }
  return 0;
}
