// tether_loadgen: many StreamTargetPose subscribers against one tetherd.
//
//   tether_loadgen --target 127.0.0.1:50051 --subscribers 100 --duration_s 30
//       [--stalled 100] [--max_rate_hz 0] [--server_pid PID] [--json out.json]
//   tether_loadgen --spawn_server build/server/main/tetherd [--spawn_config FILE] ...
//   tether_loadgen ... --stalled 100 --stalled_frozen
//   tether_loadgen --spawn_server ... --server_cpus 0 --cpus 1
//   tether_loadgen --spawn_server ... --spawn_listen unix   (or --target unix:PATH)
//
// Every subscriber is a gRPC callback-API reactor (ClientReadReactor): no
// thread per subscriber; gRPC's own callback threads run them. With
// --reader_api cq the reading ones are on completion queues instead, each
// polled by a thread of this process (--reader_threads), so a read completes
// on the thread that polled its socket (no hand-off). By default each
// subscriber has its own channel (its own TCP connection), like independent
// clients; --channels K spreads them over K connections instead. Stalled
// subscribers (--stalled M) open the stream and never read; they always get
// connections of their own so they cannot hold back the others' connection
// flow-control window. In this process gRPC's transport still reads their
// sockets and buffers what arrives (a stalled stream is one whose application
// does not read, not one whose TCP window closes). With --stalled_frozen they
// live in a child process instead (this binary, re-executed), which opens its
// streams and then stops itself with SIGSTOP: nothing reads those sockets, the
// kernel's buffers and the HTTP/2 flow-control windows fill, and the server
// meets what a hung or suspended client does to it. The child is killed at the
// end; its streams' poses are not counted. In this process, gRPC's BDP
// probing (on by default) keeps raising a stalled connection's receive window
// while the transport reads, so the server writes to such a stream at the
// full rate for minutes; --stalled_bdp_probe=false keeps the window at gRPC's
// 64 KB, full in about 2 s at 100 Hz.
//
// Measured over [warm-up end, warm-up end + duration_s]: poses delivered per
// subscriber (rate mean/min/max), sequence gaps and reorders of the reading
// subscribers, latency from measurement_time and from publish_time to receipt
// (p50/p99/max over all reading subscribers), and the server's CPU (from
// /proc/PID/stat, utime+stime) and memory (VmRSS, VmHWM from
// /proc/PID/status), sampled once a second. The server's pid is --server_pid,
// the child started by --spawn_server, or the process listening on the
// target's TCP port or Unix socket. Exit status: 0, or 1 on an error or a failed --check.
//
// --cpus and --server_cpus pin this process and the spawned server to CPU
// sets of their own (sched_setaffinity): on one machine the two otherwise
// share the cores, and the subscribers' receive work, which in a deployment
// runs on the AGV controllers and dashboards, competes with the server's.

#include <dirent.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <sched.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cinttypes>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/synchronization/mutex.h"
#include "grpcpp/grpcpp.h"
#include "server/common/cpu_latency.h"
#include "tether/v1/tracker.grpc.pb.h"
#include "tools/loadgen/stats.h"

ABSL_FLAG(std::string, target, "127.0.0.1:50051", "tetherd address (HOST:PORT or unix:PATH)");
ABSL_FLAG(int, subscribers, 10, "subscribers that read every pose");
ABSL_FLAG(int, stalled, 0, "extra subscribers that open the stream and never read");
ABSL_FLAG(double, duration_s, 10, "measurement window [s]");
ABSL_FLAG(double, warmup_s, 1, "time after the streams are open before measuring [s]");
ABSL_FLAG(double, max_rate_hz, 0, "StreamTargetPoseRequest.max_rate_hz (0 = every update)");
ABSL_FLAG(bool, include_sources, false, "StreamTargetPoseRequest.include_sources");
ABSL_FLAG(int, channels, 0, "connections for the reading subscribers (0 = one each)");
ABSL_FLAG(int, server_pid, 0,
          "the server's pid (0 = --spawn_server's child, or found by port or socket path)");
ABSL_FLAG(std::string, json, "", "also write the results as JSON to this file ('-' = stdout)");
ABSL_FLAG(std::string, spawn_server, "",
          "start this tetherd binary on a free loopback port (overrides --target) and stop it "
          "at the end");
ABSL_FLAG(std::string, spawn_config, "", "--config for the spawned tetherd");
ABSL_FLAG(std::string, spawn_listen, "tcp",
          "with --spawn_server: 'tcp' (a free loopback port) or 'unix' (a Unix socket in a "
          "fresh directory under TMPDIR, removed at the end)");
ABSL_FLAG(bool, stalled_frozen, false,
          "run the --stalled subscribers in a child process that stops itself (SIGSTOP) once "
          "its streams are open, so that nothing reads their sockets");
ABSL_FLAG(bool, frozen_child, false, "internal: the --stalled_frozen child");
ABSL_FLAG(bool, check_frozen_closed, false,
          "with --check and --stalled_frozen: also fail unless the server closed every frozen "
          "connection by the end of the window (service.keepalive_ms)");
ABSL_FLAG(std::string, cpus, "",
          "pin this process to these CPUs (a list such as 1 or 0,2-3; empty = no pinning)");
ABSL_FLAG(std::string, server_cpus, "",
          "with --spawn_server: pin the server to these CPUs (as --cpus)");
ABSL_FLAG(std::string, reader_api, "callback",
          "how the reading subscribers read: 'callback' (ClientReadReactor, gRPC's callback "
          "threads) or 'cq' (completion queues polled by --reader_threads threads of this "
          "process: no hand-off per read)");
ABSL_FLAG(int, reader_threads, 0,
          "with --reader_api cq: threads (one completion queue each; 0 = one per CPU this "
          "process may run on)");
ABSL_FLAG(bool, bdp_probe, true,
          "the readers' connections estimate the bandwidth-delay product with HTTP/2 PINGs "
          "(GRPC_ARG_HTTP2_BDP_PROBE, gRPC's default: on)");
ABSL_FLAG(bool, stalled_bdp_probe, true,
          "the same for the stalled subscribers' connections. On, gRPC raises their receive "
          "window from 64 KB as the bytes arrive, so the server goes on writing to a stream "
          "nobody reads for minutes; off, the window stays 64 KB and fills in about 2 s");
ABSL_FLAG(double, probe_s, 0.3,
          "before the run, time each of two wake-up probes (a one-byte ping-pong between two "
          "threads over pipes, on two CPUs and on one) [s]; 0 = skip");
ABSL_FLAG(bool, check, false,
          "exit 1 unless every stream opened, every reading subscriber received poses, and the "
          "latencies and server figures are sane, and a spawned server is the process found "
          "listening on the target (smoke test)");
ABSL_FLAG(double, check_min_rate_hz, 1, "with --check: the lowest acceptable per-subscriber rate");

namespace {

namespace tv1 = tether::v1;
using tether::loadgen::JsonNumber;
using tether::loadgen::Quantile;

int64_t WallNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}
int64_t MonoNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}
int64_t ToNs(const google::protobuf::Timestamp& t) {
  return t.seconds() * 1000000000LL + t.nanos();
}

// The measurement window in wall-clock ns (set before the streams start).
std::atomic<int64_t> g_window_start{INT64_MAX};
std::atomic<int64_t> g_window_end{INT64_MAX};

// What one reading subscriber saw. Written by the one thread that completes
// its reads, read by main after the stream has ended.
struct ReadStats {
  void Record(const tv1::TargetPose& msg) {
    const int64_t now = WallNs();
    const uint64_t seq = msg.sequence();
    if (now >= g_window_start.load(std::memory_order_relaxed) &&
        now < g_window_end.load(std::memory_order_relaxed)) {
      ++received;
      if (last_seq != 0 && seq > last_seq + 1) gaps += seq - last_seq - 1;
      if (last_seq != 0 && seq <= last_seq) ++reordered;
      if (msg.has_measurement_time()) {
        lat_meas_us.push_back(static_cast<float>((now - ToNs(msg.measurement_time())) / 1e3));
      }
      if (msg.has_publish_time()) {
        lat_pub_us.push_back(static_cast<float>((now - ToNs(msg.publish_time())) / 1e3));
        pub_seq.push_back(seq);
      }
    } else if (now < g_window_start.load(std::memory_order_relaxed)) {
      ++before_window;
    }
    last_seq = seq;
  }
  void Reserve(size_t n) {
    lat_meas_us.reserve(n);
    lat_pub_us.reserve(n);
    pub_seq.reserve(n);
  }

  uint64_t received = 0, before_window = 0, gaps = 0, reordered = 0, last_seq = 0;
  std::vector<float> lat_meas_us, lat_pub_us;
  std::vector<uint64_t> pub_seq;  // the sequence of each lat_pub_us entry
  grpc::Status status;
};

// A subscriber on the callback API: gRPC's callback threads run OnReadDone
// (each read's completion is handed from the thread polling the socket to a
// callback thread). Stalled subscribers are always of this kind.
class Subscriber final : public grpc::ClientReadReactor<tv1::TargetPose>, public ReadStats {
 public:
  Subscriber(bool stalled, std::function<void()> on_done)
      : stalled_(stalled), on_done_(std::move(on_done)) {}

  void Start(tv1::Tracker::Stub* stub, const tv1::StreamTargetPoseRequest& req) {
    req_ = req;
    stub->async()->StreamTargetPose(&ctx_, &req_, this);
    if (!stalled_) StartRead(&msg_);
    StartCall();
  }
  void Cancel() { ctx_.TryCancel(); }

  void OnReadDone(bool ok) override {
    if (!ok) return;  // the stream ended; OnDone follows
    Record(msg_);
    StartRead(&msg_);
  }

  void OnDone(const grpc::Status& s) override {
    status = s;
    on_done_();
  }

 private:
  const bool stalled_;
  std::function<void()> on_done_;
  grpc::ClientContext ctx_;
  tv1::StreamTargetPoseRequest req_;
  tv1::TargetPose msg_;
};

// A subscriber on the completion-queue API (--reader_api cq): a thread of
// this process blocks in its queue's Next(), which polls the sockets itself,
// so a read completes on the thread that received it, with no hand-off.
class CqSubscriber final : public ReadStats {
 public:
  explicit CqSubscriber(std::function<void()> on_done) : on_done_(std::move(on_done)) {}

  void Start(tv1::Tracker::Stub* stub, const tv1::StreamTargetPoseRequest& req,
             grpc::CompletionQueue* cq) {
    reader_ = stub->PrepareAsyncStreamTargetPose(&ctx_, req, cq);
    reader_->StartCall(&started_);
  }
  void Cancel() { ctx_.TryCancel(); }

  // One event of this subscriber's, on its queue's thread.
  struct Tag {
    CqSubscriber* self;
    enum Op { kStarted, kRead, kFinished } op;
  };
  void Handle(Tag::Op op, bool ok) {
    switch (op) {
      case Tag::kStarted:
      case Tag::kRead:
        if (op == Tag::kRead && ok) Record(msg_);
        if (ok) {
          reader_->Read(&msg_, &read_);
        } else {
          reader_->Finish(&status, &finished_);  // the stream ended
        }
        break;
      case Tag::kFinished:
        on_done_();
        break;
    }
  }

 private:
  std::function<void()> on_done_;
  grpc::ClientContext ctx_;
  tv1::TargetPose msg_;
  std::unique_ptr<grpc::ClientAsyncReader<tv1::TargetPose>> reader_;
  Tag started_{this, Tag::kStarted}, read_{this, Tag::kRead}, finished_{this, Tag::kFinished};
};

// Runs one completion queue's events until it is shut down and drained.
void DrainQueue(grpc::CompletionQueue* cq) {
  void* tag = nullptr;
  bool ok = false;
  while (cq->Next(&tag, &ok)) {
    auto* t = static_cast<CqSubscriber::Tag*>(tag);
    t->self->Handle(t->op, ok);
  }
}

// ---------------------------------------------------------------- /proc

struct ProcSample {
  bool ok = false;
  int64_t mono_ns = 0;
  double cpu_s = 0;   // utime + stime
  double rss_mb = 0;  // VmRSS
  double hwm_mb = 0;  // VmHWM
  int threads = 0;
};

ProcSample SampleProc(int pid) {
  ProcSample s;
  s.mono_ns = MonoNs();
  std::ifstream stat("/proc/" + std::to_string(pid) + "/stat");
  std::string line;
  if (!std::getline(stat, line)) return s;
  const size_t rp = line.rfind(')');
  if (rp == std::string::npos) return s;
  std::istringstream rest(line.substr(rp + 2));
  std::vector<std::string> f;
  for (std::string tok; rest >> tok;) f.push_back(tok);
  // f[0] is field 3 (state): utime = field 14, stime = field 15, threads = 20.
  if (f.size() < 18) return s;
  const double tick = static_cast<double>(sysconf(_SC_CLK_TCK));
  s.cpu_s = (std::stod(f[11]) + std::stod(f[12])) / tick;
  s.threads = std::stoi(f[17]);
  std::ifstream status("/proc/" + std::to_string(pid) + "/status");
  while (std::getline(status, line)) {
    if (line.rfind("VmRSS:", 0) == 0) s.rss_mb = std::stod(line.substr(6)) / 1024.0;
    if (line.rfind("VmHWM:", 0) == 0) s.hwm_mb = std::stod(line.substr(6)) / 1024.0;
  }
  s.ok = true;
  return s;
}

// The CPUs a process may run on, from /proc/PID/status ("0-1"; "" when
// unreadable).
std::string CpusAllowed(int pid) {
  std::ifstream status("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(status, line)) {
    if (line.rfind("Cpus_allowed_list:", 0) == 0) {
      const size_t v = line.find_first_not_of(" \t", 18);
      return v == std::string::npos ? "" : line.substr(v);
    }
  }
  return "";
}

// One row of /proc/net/tcp or /proc/net/tcp6: the local address (hex
// "ADDR:PORT"), the state (hex, "01" established, "08" CLOSE_WAIT, "0A"
// listening) and the socket's inode.
struct TcpRow {
  std::string local, state, inode;
};
std::vector<TcpRow> ReadTcpTables() {
  std::vector<TcpRow> rows;
  for (const char* table : {"/proc/net/tcp", "/proc/net/tcp6"}) {
    std::ifstream in(table);
    std::string line;
    std::getline(in, line);  // header
    while (std::getline(in, line)) {
      std::istringstream fields(line);
      std::string sl, remote, queues, timer, retr, uid, timeout;
      TcpRow row;
      fields >> sl >> row.local >> remote >> row.state >> queues >> timer >> retr >> uid >>
          timeout >> row.inode;
      rows.push_back(std::move(row));
    }
  }
  return rows;
}

// The inodes of the sockets process `pid` has open ("socket:[INODE]" links
// in /proc/PID/fd).
std::vector<std::string> SocketInodes(int pid) {
  std::vector<std::string> inodes;
  const std::string fd_dir = "/proc/" + std::to_string(pid) + "/fd";
  DIR* d = opendir(fd_dir.c_str());
  if (d == nullptr) return inodes;
  while (dirent* e = readdir(d)) {
    char target[128];
    const std::string path = fd_dir + "/" + e->d_name;
    const ssize_t n = readlink(path.c_str(), target, sizeof(target) - 1);
    if (n <= 0) continue;
    target[n] = 0;
    if (std::strncmp(target, "socket:[", 8) == 0) {
      inodes.emplace_back(target + 8, static_cast<size_t>(n) - 9);
    }
  }
  closedir(d);
  return inodes;
}

// The pid of a process that has one of the sockets `inodes` open, or 0.
int FindPidBySocketInodes(const std::vector<std::string>& inodes) {
  DIR* proc = opendir("/proc");
  if (proc == nullptr) return 0;
  int found = 0;
  while (found == 0) {
    dirent* e = readdir(proc);
    if (e == nullptr) break;
    const int pid = std::atoi(e->d_name);
    if (pid <= 0) continue;
    for (const std::string& inode : SocketInodes(pid)) {
      if (std::find(inodes.begin(), inodes.end(), inode) != inodes.end()) found = pid;
    }
  }
  closedir(proc);
  return found;
}

// The pid of the process with a listening TCP socket on `port`, or 0.
int FindPidByPort(int port) {
  std::vector<std::string> listening;
  for (const TcpRow& row : ReadTcpTables()) {
    const size_t colon = row.local.rfind(':');
    if (colon == std::string::npos || row.state != "0A") continue;
    if (std::stoi(row.local.substr(colon + 1), nullptr, 16) == port) listening.push_back(row.inode);
  }
  return listening.empty() ? 0 : FindPidBySocketInodes(listening);
}

int FindPidByUnixPath(const std::string& path) {
  std::vector<std::string> listening;
  std::ifstream in("/proc/net/unix");
  std::string line;
  std::getline(in, line);  // header
  while (std::getline(in, line)) {
    std::istringstream fields(line);
    std::string num, refs, protocol, flags, type, state, inode, socket_path;
    fields >> num >> refs >> protocol >> flags >> type >> state >> inode >> socket_path;
    if (socket_path == path && flags == "00010000") listening.push_back(inode);
  }
  return listening.empty() ? 0 : FindPidBySocketInodes(listening);
}

int FreeLoopbackPort() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  socklen_t len = sizeof(a);
  if (fd < 0 || bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)) != 0 ||
      getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) != 0) {
    if (fd >= 0) close(fd);
    return 0;
  }
  const int port = ntohs(a.sin_port);
  close(fd);
  return port;
}

// Parses a CPU list ("1", "0,2-3") into `set`; false (with `error`) on a
// malformed list or a CPU beyond CPU_SETSIZE.
bool ParseCpuList(const std::string& list, cpu_set_t* set, std::string* error) {
  CPU_ZERO(set);
  std::stringstream in(list);
  std::string item;
  int count = 0;
  while (std::getline(in, item, ',')) {
    int lo = -1, hi = -1;
    char extra = 0;
    const bool range = std::sscanf(item.c_str(), "%d-%d%c", &lo, &hi, &extra) == 2;
    if (!range && std::sscanf(item.c_str(), "%d%c", &lo, &extra) == 1) hi = lo;
    if (hi == -1) {
      *error = "'" + item + "' is not a CPU number or range";
      return false;
    }
    if (lo < 0 || hi < lo || hi >= CPU_SETSIZE) {
      *error = "'" + item + "' is out of range (0-" + std::to_string(CPU_SETSIZE - 1) + ")";
      return false;
    }
    for (int c = lo; c <= hi; ++c) CPU_SET(c, set);
    ++count;
  }
  if (count == 0) {
    *error = "empty CPU list";
    return false;
  }
  return true;
}

pid_t Spawn(const std::string& binary, const std::string& listen, const std::string& config,
            const cpu_set_t* cpus) {
  std::vector<std::string> args = {binary, "--listen", listen};
  if (!config.empty()) {
    args.push_back("--config");
    args.push_back(config);
  }
  const pid_t pid = fork();
  if (pid == 0) {
    prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (cpus != nullptr && sched_setaffinity(0, sizeof(*cpus), cpus) != 0) {
      std::perror("tether_loadgen: --server_cpus");
      _exit(127);
    }
    std::vector<char*> argv;
    for (std::string& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    execv(binary.c_str(), argv.data());
    std::perror("tether_loadgen: exec");
    _exit(127);
  }
  return pid;
}

void StopChild(pid_t pid) {
  if (pid <= 0) return;
  kill(pid, SIGTERM);
  for (int i = 0; i < 50; ++i) {
    int st = 0;
    if (waitpid(pid, &st, WNOHANG) == pid) return;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  kill(pid, SIGKILL);
  waitpid(pid, nullptr, 0);
}

// The --stalled_frozen child: this binary again, with --frozen_child, holding
// the stalled streams. Returns its pid once it reports its streams open (it
// then stops itself), or 0 after writing why to stderr.
pid_t SpawnFrozenStalled(const std::string& target, int n_stalled, double max_rate_hz,
                         bool include_sources) {
  int fds[2];
  if (pipe(fds) != 0) {
    std::perror("tether_loadgen: pipe");
    return 0;
  }
  std::vector<std::string> args = {"/proc/self/exe",
                                   "--frozen_child",
                                   "--target=" + target,
                                   "--subscribers=0",
                                   "--stalled=" + std::to_string(n_stalled),
                                   "--max_rate_hz=" + std::to_string(max_rate_hz),
                                   std::string("--include_sources=") +
                                       (include_sources ? "true" : "false"),
                                   std::string("--stalled_bdp_probe=") +
                                       (absl::GetFlag(FLAGS_stalled_bdp_probe) ? "true" : "false")};
  const pid_t pid = fork();
  if (pid == 0) {
    prctl(PR_SET_PDEATHSIG, SIGKILL);
    dup2(fds[1], STDOUT_FILENO);
    close(fds[0]);
    close(fds[1]);
    std::vector<char*> argv;
    for (std::string& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    execv(argv[0], argv.data());
    std::perror("tether_loadgen: exec");
    _exit(127);
  }
  close(fds[1]);
  // "ready\n" within 60 s (1000 connections take a while on two cores).
  std::string line;
  const int64_t deadline = MonoNs() + 60'000'000'000LL;
  fcntl(fds[0], F_SETFL, O_NONBLOCK);
  while (line.find('\n') == std::string::npos && MonoNs() < deadline) {
    char buf[64];
    const ssize_t n = read(fds[0], buf, sizeof(buf));
    if (n > 0) {
      line.append(buf, static_cast<size_t>(n));
    } else if (n == 0) {
      break;  // the child exited
    } else {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
  close(fds[0]);
  if (line.rfind("ready", 0) != 0) {
    std::fprintf(stderr, "tether_loadgen: the frozen stalled process did not get ready%s\n",
                 line.empty() ? "" : (": " + line).c_str());
    kill(pid, SIGKILL);
    waitpid(pid, nullptr, 0);
    return 0;
  }
  // Wait until it has stopped itself.
  for (int i = 0; i < 500; ++i) {
    int st = 0;
    if (waitpid(pid, &st, WUNTRACED | WNOHANG) == pid && WIFSTOPPED(st)) return pid;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  std::fprintf(stderr, "tether_loadgen: the frozen stalled process did not stop\n");
  kill(pid, SIGKILL);
  waitpid(pid, nullptr, 0);
  return 0;
}

// The TCP connections of process `pid`: how many are established, and how
// many the peer has closed (CLOSE_WAIT: the server sent its FIN; a stopped
// process's kernel still takes it). From /proc/PID/fd and /proc/net/tcp{,6}.
struct SocketStates {
  int established = 0;
  int closed_by_peer = 0;
};
SocketStates CountSocketStates(pid_t pid) {
  const std::vector<std::string> inodes = SocketInodes(static_cast<int>(pid));
  SocketStates states;
  for (const TcpRow& row : ReadTcpTables()) {
    if (std::find(inodes.begin(), inodes.end(), row.inode) == inodes.end()) continue;
    if (row.state == "01") ++states.established;
    if (row.state == "08") ++states.closed_by_peer;
  }
  return states;
}

void KillFrozen(pid_t pid) {
  if (pid <= 0) return;
  kill(pid, SIGKILL);
  waitpid(pid, nullptr, 0);
}

// ---------------------------------------------------------------- stats

struct Percentiles {
  size_t n = 0;
  double p50 = NAN, p99 = NAN, max = NAN, min = NAN;
};

Percentiles Summarise(std::vector<float>* v) {
  Percentiles p;
  p.n = v->size();
  if (v->empty()) return p;
  auto at = [&](double q) { return Quantile(v, q) / 1e3; };  // ms
  p.p50 = at(0.50);
  p.p99 = at(0.99);
  p.max = *std::max_element(v->begin(), v->end()) / 1e3;
  p.min = *std::min_element(v->begin(), v->end()) / 1e3;
  return p;
}

}  // namespace

// The machine's wake-up cost: two threads pass one byte back and forth over
// two pipes for `seconds`; the mean round trip (two wake-ups) in
// microseconds, or NaN when the threads cannot be placed as asked. On two
// CPUs a round trip wakes a CPU that went idle, which is what every hand-off
// between the server's threads, gRPC's and the readers' pays; on one CPU it
// is two context switches. On this project's virtual machine the first is
// 8 times the second unless idle CPUs poll (service.cpu_wakeup_latency_us,
// docs/performance.md), and both move with the host's load, so each report
// carries them.
double WakeRoundTripUs(bool same_cpu, double seconds) {
  cpu_set_t allowed;
  CPU_ZERO(&allowed);
  if (sched_getaffinity(0, sizeof allowed, &allowed) != 0) return NAN;
  std::vector<int> cpus;
  for (int c = 0; c < CPU_SETSIZE; ++c) {
    if (CPU_ISSET(c, &allowed)) cpus.push_back(c);
  }
  if (cpus.empty() || (!same_cpu && cpus.size() < 2)) return NAN;
  int ping[2], pong[2];
  if (pipe(ping) != 0) return NAN;
  if (pipe(pong) != 0) {
    close(ping[0]);
    close(ping[1]);
    return NAN;
  }
  auto pin = [](int cpu) {
    cpu_set_t one;
    CPU_ZERO(&one);
    CPU_SET(cpu, &one);
    return pthread_setaffinity_np(pthread_self(), sizeof one, &one) == 0;
  };
  std::atomic<bool> placed{true};
  std::thread echo([&] {
    if (!pin(same_cpu ? cpus[0] : cpus[1])) placed = false;
    char b;
    while (read(ping[0], &b, 1) == 1 && b != 0) {
      if (write(pong[1], &b, 1) != 1) break;
    }
    // The timer may be waiting for this thread's answer: end its read.
    close(pong[1]);
    pong[1] = -1;
  });
  double result = NAN;
  std::thread timer([&] {
    if (!pin(cpus[0])) placed = false;
    const auto start = std::chrono::steady_clock::now();
    const auto until = start + std::chrono::duration<double>(seconds);
    int64_t trips = 0;
    char b = 1;
    auto now = start;
    while (now < until) {
      if (write(ping[1], &b, 1) != 1 || read(pong[0], &b, 1) != 1) return;
      ++trips;
      now = std::chrono::steady_clock::now();
    }
    result = std::chrono::duration<double, std::micro>(now - start).count() / trips;
  });
  timer.join();
  const char stop = 0;
  (void)!write(ping[1], &stop, 1);
  echo.join();
  for (int fd : {ping[0], ping[1], pong[0]}) close(fd);  // pong[1]: closed by the echo thread
  return placed ? result : NAN;
}

int main(int argc, char** argv) {
  // As in tetherd: Debian's Abseil checks every mutex acquisition (gRPC's
  // own included) for lock-order cycles, about 5 % of this tool's samples under
  // load (docs/performance.md); the readers' cost is what is measured here.
  absl::SetMutexDeadlockDetectionMode(absl::OnDeadlockCycle::kIgnore);
  absl::SetProgramUsageMessage(
      "StreamTargetPose load generator: tether_loadgen --target HOST:PORT --subscribers N "
      "[--stalled M] [--duration_s S] [--max_rate_hz HZ] [--json FILE]");
  absl::ParseCommandLine(argc, argv);
  const int n_active = absl::GetFlag(FLAGS_subscribers);
  const bool frozen_child = absl::GetFlag(FLAGS_frozen_child);
  const bool stalled_frozen = absl::GetFlag(FLAGS_stalled_frozen) && !frozen_child;
  // With --stalled_frozen this process holds none of the stalled streams.
  const int n_stalled_total = absl::GetFlag(FLAGS_stalled);
  const int n_stalled = stalled_frozen ? 0 : n_stalled_total;
  const double duration_s = absl::GetFlag(FLAGS_duration_s);
  const double warmup_s = absl::GetFlag(FLAGS_warmup_s);
  if (n_active < 0 || n_stalled_total < 0 || n_active + n_stalled_total == 0 ||
      !(duration_s > 0) || warmup_s < 0) {
    std::fprintf(stderr, "tether_loadgen: need subscribers + stalled >= 1, duration_s > 0\n");
    return 1;
  }
  const std::string reader_api = absl::GetFlag(FLAGS_reader_api);
  if (reader_api != "callback" && reader_api != "cq") {
    std::fprintf(stderr, "tether_loadgen: --reader_api must be 'callback' or 'cq', not '%s'\n",
                 reader_api.c_str());
    return 1;
  }
  const bool use_cq = reader_api == "cq";
  if (absl::GetFlag(FLAGS_reader_threads) < 0) {
    std::fprintf(stderr, "tether_loadgen: --reader_threads must be >= 0\n");
    return 1;
  }
  // One connection per subscriber needs file descriptors.
  rlimit rl{};
  if (getrlimit(RLIMIT_NOFILE, &rl) == 0 && rl.rlim_cur < rl.rlim_max) {
    rl.rlim_cur = rl.rlim_max;
    setrlimit(RLIMIT_NOFILE, &rl);
  }

  // Pinning first, so that gRPC's threads inherit it.
  cpu_set_t self_cpus, server_cpus;
  const std::string cpus_flag = absl::GetFlag(FLAGS_cpus);
  const std::string server_cpus_flag = absl::GetFlag(FLAGS_server_cpus);
  std::string cpu_error;
  if (!cpus_flag.empty()) {
    if (!ParseCpuList(cpus_flag, &self_cpus, &cpu_error)) {
      std::fprintf(stderr, "tether_loadgen: --cpus: %s\n", cpu_error.c_str());
      return 1;
    }
    if (sched_setaffinity(0, sizeof(self_cpus), &self_cpus) != 0) {
      std::fprintf(stderr, "tether_loadgen: --cpus %s: %s (this machine has %u CPUs)\n",
                   cpus_flag.c_str(), std::strerror(errno), std::thread::hardware_concurrency());
      return 1;
    }
  }
  if (!server_cpus_flag.empty()) {
    if (absl::GetFlag(FLAGS_spawn_server).empty()) {
      std::fprintf(stderr, "tether_loadgen: --server_cpus needs --spawn_server\n");
      return 1;
    }
    if (!ParseCpuList(server_cpus_flag, &server_cpus, &cpu_error)) {
      std::fprintf(stderr, "tether_loadgen: --server_cpus: %s\n", cpu_error.c_str());
      return 1;
    }
  }

  // --reader_api cq: one polling thread per CPU this process may use.
  int reader_threads = absl::GetFlag(FLAGS_reader_threads);
  if (reader_threads == 0) {
    cpu_set_t allowed;
    reader_threads = sched_getaffinity(0, sizeof(allowed), &allowed) == 0 ? CPU_COUNT(&allowed) : 1;
  }
  reader_threads = std::max(1, std::min(reader_threads, std::max(1, n_active)));

  std::string target = absl::GetFlag(FLAGS_target);
  pid_t child = 0;
  int server_pid = absl::GetFlag(FLAGS_server_pid);
  const std::string spawn_listen = absl::GetFlag(FLAGS_spawn_listen);
  if (spawn_listen != "tcp" && spawn_listen != "unix") {
    std::fprintf(stderr, "tether_loadgen: --spawn_listen: expected tcp or unix, got '%s'\n",
                 spawn_listen.c_str());
    return 1;
  }
  std::string socket_dir;  // --spawn_listen unix: removed at the end
  struct SocketDirRemover {
    const std::string& dir;
    ~SocketDirRemover() {
      if (dir.empty()) return;
      unlink((dir + "/tetherd.sock").c_str());
      rmdir(dir.c_str());
    }
  } socket_dir_remover{socket_dir};
  if (const std::string bin = absl::GetFlag(FLAGS_spawn_server); !bin.empty()) {
    if (spawn_listen == "unix") {
      const char* tmp = std::getenv("TMPDIR");
      std::string pattern =
          std::string(tmp != nullptr && *tmp ? tmp : "/tmp") + "/tether-loadgen-XXXXXX";
      if (mkdtemp(pattern.data()) == nullptr) {
        std::fprintf(stderr, "tether_loadgen: mkdtemp %s: %s\n", pattern.c_str(),
                     std::strerror(errno));
        return 1;
      }
      socket_dir = pattern;
      target = "unix:" + socket_dir + "/tetherd.sock";
    } else {
      const int port = FreeLoopbackPort();
      if (port == 0) {
        std::fprintf(stderr, "tether_loadgen: no free loopback port\n");
        return 1;
      }
      target = "127.0.0.1:" + std::to_string(port);
    }
    child = Spawn(bin, target, absl::GetFlag(FLAGS_spawn_config),
                  server_cpus_flag.empty() ? nullptr : &server_cpus);
    if (server_pid == 0) server_pid = child;
  }
  pid_t frozen = 0;
  auto fail = [&](const std::string& msg) {
    std::fprintf(stderr, "tether_loadgen: %s\n", msg.c_str());
    KillFrozen(frozen);
    StopChild(child);
    return 1;
  };

  // Connections: the readers' (one each or --channels), and one per stalled.
  const int n_reader_channels =
      absl::GetFlag(FLAGS_channels) > 0 ? std::min(absl::GetFlag(FLAGS_channels), std::max(1, n_active))
                                        : n_active;
  std::vector<std::shared_ptr<grpc::Channel>> channels;
  std::vector<std::unique_ptr<tv1::Tracker::Stub>> stubs;
  for (int i = 0; i < n_reader_channels + n_stalled; ++i) {
    grpc::ChannelArguments args;
    args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);  // a connection of its own
    args.SetInt("tether.loadgen.channel", i);
    const bool stalled_channel = i >= n_reader_channels;
    if (!absl::GetFlag(stalled_channel ? FLAGS_stalled_bdp_probe : FLAGS_bdp_probe)) {
      args.SetInt(GRPC_ARG_HTTP2_BDP_PROBE, 0);
    }
    channels.push_back(grpc::CreateCustomChannel(target, grpc::InsecureChannelCredentials(), args));
    stubs.push_back(tv1::Tracker::NewStub(channels.back()));
  }
  // Wait until the server accepts connections (a spawned one needs to start).
  const auto ready_deadline = std::chrono::system_clock::now() + std::chrono::seconds(30);
  for (auto& ch : channels) {
    if (!ch->WaitForConnected(ready_deadline)) {
      return fail("cannot connect to " + target + " within 30 s");
    }
  }
  // The process listening on the target (its TCP port or Unix socket).
  const int listening_pid = [&target] {
    if (target.rfind("unix:", 0) == 0) {
      std::string path = target.substr(5);
      if (path.rfind("//", 0) == 0) path = path.substr(2);  // unix:///abs
      return FindPidByUnixPath(path);
    }
    const size_t colon = target.rfind(':');
    return colon == std::string::npos ? 0 : FindPidByPort(std::atoi(target.c_str() + colon + 1));
  }();
  if (server_pid == 0) server_pid = listening_pid;
  if (absl::GetFlag(FLAGS_check) && child != 0 && listening_pid != child) {
    return fail("the process listening on " + target + " is pid " + std::to_string(listening_pid) +
                ", not the spawned tetherd (" + std::to_string(child) + ")");
  }
  // The machine's state for this run: the server is up (and holds its
  // wake-up latency request, if any), no stream is open yet.
  const double probe_s = frozen_child ? 0.0 : absl::GetFlag(FLAGS_probe_s);
  const double wake_cross_us = probe_s > 0 ? WakeRoundTripUs(false, probe_s) : NAN;
  const double wake_same_us = probe_s > 0 ? WakeRoundTripUs(true, probe_s) : NAN;
  // The kernel's limit over every process's PM QoS requests (-1: unreadable,
  // root only by default).
  const int cpu_latency_limit_us = tether::CurrentCpuLatencyLimitUs().value_or(-1);
  if (stalled_frozen && n_stalled_total > 0) {
    frozen = SpawnFrozenStalled(target, n_stalled_total, absl::GetFlag(FLAGS_max_rate_hz),
                                absl::GetFlag(FLAGS_include_sources));
    if (frozen == 0) return fail("cannot start the frozen stalled subscribers");
  }

  std::mutex mu;
  std::condition_variable cv;
  int done = 0;
  auto on_done = [&] {
    std::lock_guard<std::mutex> lock(mu);
    ++done;
    cv.notify_all();
  };
  tv1::StreamTargetPoseRequest req;
  req.set_max_rate_hz(absl::GetFlag(FLAGS_max_rate_hz));
  req.set_include_sources(absl::GetFlag(FLAGS_include_sources));

  const int64_t t_open = WallNs();
  g_window_start = t_open + static_cast<int64_t>(warmup_s * 1e9);
  g_window_end = g_window_start + static_cast<int64_t>(duration_s * 1e9);
  // Readers first (callback or completion-queue), then the stalled ones.
  std::vector<std::unique_ptr<Subscriber>> subs;         // callback readers, then stalled
  std::vector<std::unique_ptr<CqSubscriber>> cq_subs;    // completion-queue readers
  std::vector<std::unique_ptr<grpc::CompletionQueue>> queues;  // --reader_api cq: one per thread
  for (int k = 0; use_cq && k < reader_threads; ++k) {
    queues.push_back(std::make_unique<grpc::CompletionQueue>());
  }
  std::vector<std::thread> queue_threads;
  std::vector<ReadStats*> readers;
  const size_t per_reader = static_cast<size_t>((warmup_s + duration_s) * 200);
  for (int i = 0; i < n_active; ++i) {
    tv1::Tracker::Stub* stub = stubs[i % n_reader_channels].get();
    if (use_cq) {
      cq_subs.push_back(std::make_unique<CqSubscriber>(on_done));
      cq_subs.back()->Reserve(per_reader);
      cq_subs.back()->Start(stub, req, queues[i % queues.size()].get());
      readers.push_back(cq_subs.back().get());
    } else {
      subs.push_back(std::make_unique<Subscriber>(false, on_done));
      subs.back()->Reserve(per_reader);
      subs.back()->Start(stub, req);
      readers.push_back(subs.back().get());
    }
  }
  for (auto& q : queues) queue_threads.emplace_back(DrainQueue, q.get());
  std::vector<Subscriber*> stalled_subs;
  for (int i = 0; i < n_stalled; ++i) {
    subs.push_back(std::make_unique<Subscriber>(true, on_done));
    subs.back()->Start(stubs[n_reader_channels + i].get(), req);
    stalled_subs.push_back(subs.back().get());
  }
  const int n_streams = n_active + n_stalled;
  const double open_ms = (WallNs() - t_open) / 1e6;
  if (frozen_child) {
    // Let the server accept every stream and start writing, then freeze.
    std::this_thread::sleep_for(std::chrono::seconds(1));
    std::printf("ready %d\n", n_stalled);
    std::fflush(stdout);
    raise(SIGSTOP);
    // Continued (SIGCONT) instead of killed: end quietly.
    _exit(0);
  }

  // Sample the server (and ourselves) once a second through the window.
  auto sleep_until_wall = [](int64_t wall_ns) {
    const int64_t d = wall_ns - WallNs();
    if (d > 0) std::this_thread::sleep_for(std::chrono::nanoseconds(d));
  };
  sleep_until_wall(g_window_start);
  std::vector<ProcSample> server_samples, self_samples;
  const int self_pid = static_cast<int>(getpid());
  // At whole seconds into the window while at least 0.5 s remain, then at its end.
  for (int k = 0; g_window_start + static_cast<int64_t>((k + 0.5) * 1e9) < g_window_end; ++k) {
    sleep_until_wall(g_window_start + static_cast<int64_t>(k * 1e9));
    if (server_pid > 0) server_samples.push_back(SampleProc(server_pid));
    self_samples.push_back(SampleProc(self_pid));
  }
  sleep_until_wall(g_window_end);
  if (server_pid > 0) server_samples.push_back(SampleProc(server_pid));
  self_samples.push_back(SampleProc(self_pid));

  SocketStates frozen_states;
  if (frozen > 0) frozen_states = CountSocketStates(frozen);

  // End every stream and wait for OnDone (bounded).
  int streams_failed_early = 0;
  std::string first_error;
  {
    std::lock_guard<std::mutex> lock(mu);
    streams_failed_early = done;  // streams that ended by themselves in the window
  }
  for (auto& s : subs) s->Cancel();
  for (auto& s : cq_subs) s->Cancel();
  {
    std::unique_lock<std::mutex> lock(mu);
    cv.wait_for(lock, std::chrono::seconds(10), [&] { return done == n_streams; });
    if (done != n_streams) {
      std::fprintf(stderr, "tether_loadgen: %d streams did not end after cancel\n",
                   n_streams - done);
      KillFrozen(frozen);
      StopChild(child);
      std::fflush(stdout);
      _exit(1);
    }
  }
  // Every stream has finished: nothing more comes from the queues.
  for (auto& q : queues) q->Shutdown();
  for (auto& t : queue_threads) t.join();
  std::vector<const ReadStats*> all_streams(readers.begin(), readers.end());
  all_streams.insert(all_streams.end(), stalled_subs.begin(), stalled_subs.end());
  int failed = 0;
  for (const ReadStats* s : all_streams) {
    if (!s->status.ok() && s->status.error_code() != grpc::StatusCode::CANCELLED) {
      ++failed;
      if (first_error.empty()) {
        first_error = std::to_string(static_cast<int>(s->status.error_code())) + " " +
                      s->status.error_message();
      }
    }
  }

  // Aggregate the reading subscribers.
  std::vector<float> meas, pub;
  double rate_sum = 0, rate_min = INFINITY, rate_max = 0;
  uint64_t gaps = 0, reordered = 0, received = 0;
  int with_gaps = 0, silent = 0;
  for (const ReadStats* r : readers) {
    const ReadStats& s = *r;
    const double rate = s.received / duration_s;
    rate_sum += rate;
    rate_min = std::min(rate_min, rate);
    rate_max = std::max(rate_max, rate);
    gaps += s.gaps;
    reordered += s.reordered;
    received += s.received;
    with_gaps += s.gaps > 0;
    silent += s.received == 0;
    meas.insert(meas.end(), s.lat_meas_us.begin(), s.lat_meas_us.end());
    pub.insert(pub.end(), s.lat_pub_us.begin(), s.lat_pub_us.end());
  }
  uint64_t stalled_received = 0;
  for (const Subscriber* s : stalled_subs) stalled_received += s->received;
  const double rate_mean = n_active > 0 ? rate_sum / n_active : 0;
  if (n_active == 0) rate_min = 0;
  const Percentiles pm = Summarise(&meas), pp = Summarise(&pub);
  // Per pose, over the readers that got it: its first receipt (publish ->
  // the earliest reader) and its fan-out spread (the latest reader minus the
  // earliest): how much of the latency is one write, and how much the
  // server's and this process's serial work over the readers.
  std::vector<float> first_us, spread_us;
  {
    std::map<uint64_t, std::pair<float, float>> by_pose;  // sequence -> (min, max)
    for (const ReadStats* r : readers) {
      const ReadStats& s = *r;
      for (size_t k = 0; k < s.pub_seq.size(); ++k) {
        auto [it, fresh] = by_pose.try_emplace(s.pub_seq[k], s.lat_pub_us[k], s.lat_pub_us[k]);
        if (!fresh) {
          it->second.first = std::min(it->second.first, s.lat_pub_us[k]);
          it->second.second = std::max(it->second.second, s.lat_pub_us[k]);
        }
      }
    }
    for (const auto& [seq, mm] : by_pose) {
      first_us.push_back(mm.first);
      spread_us.push_back(mm.second - mm.first);
    }
  }
  const Percentiles pfirst = Summarise(&first_us), pspread = Summarise(&spread_us);

  auto cpu_pct = [](const ProcSample& a, const ProcSample& b) -> double {
    if (!a.ok || !b.ok || b.mono_ns <= a.mono_ns) return NAN;
    return 100.0 * (b.cpu_s - a.cpu_s) / ((b.mono_ns - a.mono_ns) / 1e9);
  };
  auto span = [&](const std::vector<ProcSample>& v, double* first, double* last, double* mean,
                  const ProcSample** s0, const ProcSample** s1) {
    *first = *last = *mean = NAN;
    *s0 = *s1 = nullptr;
    if (v.size() < 2) return;
    *first = cpu_pct(v[0], v[1]);
    *last = cpu_pct(v[v.size() - 2], v.back());
    *mean = cpu_pct(v.front(), v.back());
    *s0 = &v.front();
    *s1 = &v.back();
  };
  double srv_first, srv_last, srv_mean, self_first, self_last, self_mean;
  const ProcSample *srv0, *srv1, *self0, *self1;
  span(server_samples, &srv_first, &srv_last, &srv_mean, &srv0, &srv1);
  span(self_samples, &self_first, &self_last, &self_mean, &self0, &self1);
  double srv_hwm = NAN;
  for (const ProcSample& s : server_samples) {
    if (s.ok) srv_hwm = std::isnan(srv_hwm) ? s.hwm_mb : std::max(srv_hwm, s.hwm_mb);
  }

  // Human table.
  const std::string reader_desc =
      use_cq ? "completion queues, " + std::to_string(reader_threads) + " threads" : "callback API";
  std::printf("tether_loadgen: %s, %d reading (%s) + %d stalled%s subscribers on %d + %d "
              "connections, max_rate_hz %g, window %.1f s after %.1f s warm-up (streams opened in "
              "%.0f ms)\n",
              target.c_str(), n_active, reader_desc.c_str(), n_stalled_total,
              stalled_frozen ? " (frozen process)" : "", n_reader_channels, n_stalled_total,
              absl::GetFlag(FLAGS_max_rate_hz), duration_s, warmup_s, open_ms);
  // The affinity as the kernel reports it, not as asked.
  const std::string server_allowed = server_pid > 0 ? CpusAllowed(server_pid) : "";
  const std::string self_allowed = CpusAllowed(getpid());
  if (!cpus_flag.empty() || !server_cpus_flag.empty()) {
    std::printf("  %-44s server %s, load generator %s\n", "CPUs allowed (Cpus_allowed_list)",
                server_allowed.c_str(), self_allowed.c_str());
  }
  if (probe_s > 0) {
    const std::string limit = cpu_latency_limit_us < 0 ? "unreadable"
                              : cpu_latency_limit_us == 2000000000
                                  ? "none"
                                  : std::to_string(cpu_latency_limit_us) + " us";
    std::printf("  %-44s two CPUs %.1f  one CPU %.1f  (CPU wake-up limit: %s)\n",
                "machine: wake-up round trip [us]", wake_cross_us, wake_same_us, limit.c_str());
  }
  std::printf("  %-44s %s\n", "streams failed (not CANCELLED at the end)",
              failed == 0 ? "0" : (std::to_string(failed) + " (first: " + first_error + ")").c_str());
  if (streams_failed_early > 0) {
    std::printf("  %-44s %d\n", "streams ended before the window closed", streams_failed_early);
  }
  std::printf("  %-44s mean %.2f  min %.2f  max %.2f\n", "delivered rate per reader [Hz]", rate_mean,
              rate_min, rate_max);
  std::printf("  %-44s %" PRIu64 " poses, %" PRIu64 " gaps (missing sequence numbers) in %d readers, "
              "%" PRIu64 " reordered, %d readers got none\n",
              "readers' poses in the window", received, gaps, with_gaps, reordered, silent);
  if (n_stalled > 0) {
    std::printf("  %-44s %" PRIu64 "\n", "stalled subscribers' poses (expect 0)", stalled_received);
  }
  if (frozen > 0) {
    std::printf("  %-44s %d closed by the server, %d still open\n",
                "frozen connections at the end of the window", frozen_states.closed_by_peer,
                frozen_states.established);
  }
  std::printf("  %-44s p50 %.3f  p99 %.3f  max %.3f  (n %zu)\n",
              "latency measurement_time -> receipt [ms]", pm.p50, pm.p99, pm.max, pm.n);
  std::printf("  %-44s p50 %.3f  p99 %.3f  max %.3f  (min %.3f)\n", "latency publish_time -> receipt [ms]",
              pp.p50, pp.p99, pp.max, pp.min);
  std::printf("  %-44s p50 %.3f  p99 %.3f  max %.3f  (n %zu poses)\n",
              "per pose: publish -> first reader [ms]", pfirst.p50, pfirst.p99, pfirst.max,
              pfirst.n);
  std::printf("  %-44s p50 %.3f  p99 %.3f  max %.3f\n", "per pose: last reader - first [ms]",
              pspread.p50, pspread.p99, pspread.max);
  if (srv0 != nullptr) {
    std::printf("  %-44s first 1 s %.1f  last 1 s %.1f  mean %.1f  (pid %d, %d threads)\n",
                "server CPU [% of one core]", srv_first, srv_last, srv_mean, server_pid,
                srv1->threads);
    std::printf("  %-44s start %.1f  end %.1f  growth %+.1f  peak (VmHWM) %.1f\n",
                "server RSS [MB]", srv0->rss_mb, srv1->rss_mb, srv1->rss_mb - srv0->rss_mb, srv_hwm);
  } else {
    std::printf("  %-44s (no server pid: pass --server_pid)\n", "server CPU / RSS");
  }
  if (self0 != nullptr) {
    std::printf("  %-44s mean %.1f  (RSS %.1f MB at the end)\n", "load generator CPU [% of one core]",
                self_mean, self1->rss_mb);
  }

  if (const std::string json_path = absl::GetFlag(FLAGS_json); !json_path.empty()) {
    std::ostringstream j;
    j << "{\n  \"target\": \"" << target << "\",\n"
      << "  \"cpus_allowed\": \"" << self_allowed << "\",\n"
      << "  \"server_cpus_allowed\": \"" << server_allowed << "\",\n"
      << "  \"wake_round_trip_us\": {\"two_cpus\": " << JsonNumber(wake_cross_us)
      << ", \"one_cpu\": " << JsonNumber(wake_same_us) << "},\n"
      << "  \"cpu_latency_limit_us\": "
      << (cpu_latency_limit_us < 0 ? "null" : std::to_string(cpu_latency_limit_us)) << ",\n"
      << "  \"reader_api\": \"" << reader_api << "\",\n"
      << "  \"reader_threads\": " << (use_cq ? reader_threads : 0) << ",\n"
      << "  \"subscribers\": " << n_active << ",\n  \"stalled\": " << n_stalled_total << ",\n"
      << "  \"stalled_frozen\": " << (stalled_frozen ? "true" : "false") << ",\n"
      << "  \"frozen_connections_closed\": " << frozen_states.closed_by_peer << ",\n"
      << "  \"frozen_connections_open\": " << frozen_states.established << ",\n"
      << "  \"connections\": " << n_reader_channels + n_stalled_total << ",\n"
      << "  \"max_rate_hz\": " << JsonNumber(absl::GetFlag(FLAGS_max_rate_hz)) << ",\n"
      << "  \"duration_s\": " << JsonNumber(duration_s)
      << ",\n  \"warmup_s\": " << JsonNumber(warmup_s) << ",\n"
      << "  \"streams_failed\": " << failed << ",\n"
      << "  \"streams_ended_early\": " << streams_failed_early << ",\n"
      << "  \"rate_hz\": {\"mean\": " << JsonNumber(rate_mean)
      << ", \"min\": " << JsonNumber(rate_min) << ", \"max\": " << JsonNumber(rate_max) << "},\n"
      << "  \"poses\": " << received << ",\n  \"gaps\": " << gaps << ",\n"
      << "  \"readers_with_gaps\": " << with_gaps << ",\n  \"reordered\": " << reordered << ",\n"
      << "  \"readers_without_poses\": " << silent << ",\n"
      << "  \"stalled_poses\": " << (stalled_frozen ? "null" : std::to_string(stalled_received))
      << ",\n"
      << "  \"latency_measurement_ms\": {\"p50\": " << JsonNumber(pm.p50)
      << ", \"p99\": " << JsonNumber(pm.p99) << ", \"max\": " << JsonNumber(pm.max)
      << ", \"n\": " << pm.n << "},\n"
      << "  \"latency_publish_ms\": {\"p50\": " << JsonNumber(pp.p50)
      << ", \"p99\": " << JsonNumber(pp.p99) << ", \"max\": " << JsonNumber(pp.max)
      << ", \"min\": " << JsonNumber(pp.min) << "},\n"
      << "  \"pose_first_receipt_ms\": {\"p50\": " << JsonNumber(pfirst.p50)
      << ", \"p99\": " << JsonNumber(pfirst.p99) << ", \"max\": " << JsonNumber(pfirst.max)
      << ", \"n\": " << pfirst.n << "},\n"
      << "  \"pose_spread_ms\": {\"p50\": " << JsonNumber(pspread.p50)
      << ", \"p99\": " << JsonNumber(pspread.p99) << ", \"max\": " << JsonNumber(pspread.max)
      << "},\n"
      << "  \"server\": {\"pid\": " << server_pid
      << ", \"cpu_pct_first_s\": " << JsonNumber(srv_first)
      << ", \"cpu_pct_last_s\": " << JsonNumber(srv_last)
      << ", \"cpu_pct_mean\": " << JsonNumber(srv_mean)
      << ", \"rss_mb_start\": " << JsonNumber(srv0 ? srv0->rss_mb : NAN)
      << ", \"rss_mb_end\": " << JsonNumber(srv1 ? srv1->rss_mb : NAN)
      << ", \"rss_mb_peak\": " << JsonNumber(srv_hwm)
      << ", \"threads\": " << (srv1 ? srv1->threads : 0) << ",\n    \"rss_mb_series\": [";
    for (size_t i = 0; i < server_samples.size(); ++i) {
      j << (i ? ", " : "") << JsonNumber(server_samples[i].ok ? server_samples[i].rss_mb : NAN);
    }
    j << "]},\n  \"loadgen_cpu_pct_mean\": " << JsonNumber(self_mean) << "\n}\n";
    if (json_path == "-") {
      std::fputs(j.str().c_str(), stdout);
    } else {
      std::ofstream out(json_path);
      out << j.str();
      if (!out) return fail("cannot write " + json_path);
    }
  }
  std::fflush(stdout);

  int rc = 0;
  if (absl::GetFlag(FLAGS_check)) {
    std::vector<std::string> problems;
    if (failed > 0) problems.push_back("streams failed: " + first_error);
    if (silent > 0) problems.push_back(std::to_string(silent) + " readers received no pose");
    if (stalled_received > 0) {
      problems.push_back(std::to_string(stalled_received) + " poses read by stalled subscribers");
    }
    if (n_active > 0 && !(rate_min >= absl::GetFlag(FLAGS_check_min_rate_hz))) {
      problems.push_back("min rate " + JsonNumber(rate_min) + " Hz < --check_min_rate_hz");
    }
    if (n_active > 0 && !(pm.p50 > 0 && pm.max < 1000)) {
      problems.push_back("measurement latency not in (0, 1000) ms");
    }
    if (n_active > 0 && !(pp.min > -1 && pp.max < 1000)) {
      problems.push_back("publish latency not in (-1, 1000) ms");
    }
    if (srv0 == nullptr || !(srv0->rss_mb > 0) || !(srv_mean >= 0)) {
      problems.push_back("no server CPU/RSS figures");
    }
    // Pinning took: the kernel's affinity is the set asked for.
    auto same_cpus = [](const std::string& allowed, const cpu_set_t& want) {
      cpu_set_t got;
      std::string ignored;
      return ParseCpuList(allowed, &got, &ignored) && CPU_EQUAL(&got, &want);
    };
    if (!server_cpus_flag.empty() && !same_cpus(server_allowed, server_cpus)) {
      problems.push_back("server CPUs allowed '" + server_allowed + "', asked for '" +
                         server_cpus_flag + "'");
    }
    if (!cpus_flag.empty() && !same_cpus(self_allowed, self_cpus)) {
      problems.push_back("load generator CPUs allowed '" + self_allowed + "', asked for '" +
                         cpus_flag + "'");
    }
    if (absl::GetFlag(FLAGS_check_frozen_closed) &&
        (frozen == 0 || frozen_states.established > 0 || frozen_states.closed_by_peer == 0)) {
      problems.push_back(std::to_string(frozen_states.established) +
                         " frozen connections still open (closed: " +
                         std::to_string(frozen_states.closed_by_peer) + ")");
    }
    for (const std::string& p : problems) std::fprintf(stderr, "tether_loadgen: check: %s\n", p.c_str());
    if (!problems.empty()) rc = 1;
  }
  KillFrozen(frozen);
  StopChild(child);
  return rc;
}
