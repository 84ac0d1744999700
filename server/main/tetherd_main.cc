// tetherd: the Tether service. Runs the pipeline on a source (the built-in
// simulator by default, a recording, or real sensors) and serves tether.v1.
//
//   tetherd [--config FILE] [--listen ADDR] [--record FILE] [--replay FILE]
//
// SIGTERM/SIGINT: health goes NOT_SERVING, every stream ends with
// UNAVAILABLE, and the process exits within 2 s.

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <fstream>
#include <iostream>
#include <memory>
#include <optional>
#include <sstream>
#include <thread>
#include <tuple>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/strings/match.h"
#include "grpcpp/resource_quota.h"
#include "absl/synchronization/mutex.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "grpc/health/v1/health.pb.h"
#include "grpcpp/ext/proto_server_reflection_plugin.h"
#include "grpcpp/health_check_service_interface.h"
#include "grpcpp/server_builder.h"
#include "server/common/cpu_latency.h"
#include "server/config/config.h"
#include "server/engine/engine.h"
#include "server/identity/operator_store.h"
#include "server/perception/pipeline.h"
#include "server/identity/sqlite_operator_store.h"
#if TETHER_HAVE_POSTGRES
#include "server/identity/caching_operator_store.h"
#endif
#include "server/service/listen_address.h"
#include "server/service/tracker_service.h"
#include "server/sim/simulator.h"

ABSL_FLAG(std::string, config, "", "YAML configuration file (default: built-in simulator)");
ABSL_FLAG(std::string, listen, "", "address to serve on (default: service.listen, 127.0.0.1:50051)");
ABSL_FLAG(std::string, record, "", "write every input, output and ground truth to this file");
ABSL_FLAG(std::string, replay, "", "re-run the inputs of a recording instead of the configured source");
ABSL_FLAG(double, replay_speed, 1.0, "replay pace: 1 = as recorded, 0 = as fast as possible");
ABSL_FLAG(bool, exit_when_done, false, "exit once the source has ended (replay, bounded simulation)");

namespace tether {
namespace {

constexpr char kSimOperatorId[] = "sim-operator";

int Fail(const std::string& message) {
  std::cerr << "tetherd: " << message << "\n";
  return 2;
}

// A non-empty PEM file.
bool ReadPem(const std::string& path, std::string* out) {
  std::ifstream in(path);
  if (!in) return false;
  std::stringstream text;
  text << in.rdbuf();
  *out = text.str();
  return absl::StrContains(*out, "-----BEGIN ");
}

std::string ReadFile(const std::string& path) {
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

int Main(int argc, char** argv) {
  // Debian's Abseil checks every mutex acquisition for lock-order cycles: a
  // measured ~5 % of the server's time under load (docs/performance.md).
  absl::SetMutexDeadlockDetectionMode(absl::OnDeadlockCycle::kIgnore);
  absl::SetProgramUsageMessage(
      "the Tether service: tetherd [--config FILE] [--listen ADDR] [--record FILE] [--replay FILE]");
  absl::ParseCommandLine(argc, argv);

  // Block the shutdown signals in every thread; one thread waits for them.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  config::TetherConfig config = config::DefaultConfig();
  std::string config_yaml;
  if (const std::string path = absl::GetFlag(FLAGS_config); !path.empty()) {
    auto loaded = config::LoadConfigFile(path);
    if (!loaded.ok()) return Fail(std::string(loaded.status().message()));
    config = *loaded;
    config_yaml = ReadFile(path);
  }
  if (const std::string listen = absl::GetFlag(FLAGS_listen); !listen.empty()) {
    config.service.listen = listen;
  }

  // The source.
  std::unique_ptr<SourceInterface> source;
  std::optional<TargetChange> sim_operator;
  bool simulated = false;
  bool live = false;  // source: serial
  double speed = 1.0;
  if (const std::string replay = absl::GetFlag(FLAGS_replay); !replay.empty()) {
    auto s = MakeReplaySource(replay);
    if (!s.ok()) return Fail(std::string(s.status().message()));
    source = std::move(*s);
    // A simulator recording replays with the calibration it ran with.
    if (source->recorded_source() == "simulator") sim::CalibrateForSimulator(&config);
    speed = absl::GetFlag(FLAGS_replay_speed);
    if (!(speed >= 0)) return Fail("--replay_speed: must be >= 0");
  } else if (config.source == config::SourceKind::kSimulator) {
    // The simulated robot is calibrated (anchors without an offset model get
    // the simulated sensor's).
    sim::CalibrateForSimulator(&config);
    auto s = MakeSimulatorSource(config, absl::Now());
    if (!s.ok()) return Fail(std::string(s.status().message()));
    source = std::move(*s);
    sim_operator = source->SimulatedOperator();
    simulated = true;
    speed = config.simulator.realtime_factor;
  } else if (config.source == config::SourceKind::kReplay) {
    auto s = MakeReplaySource(config.replay_file);
    if (!s.ok()) return Fail(std::string(s.status().message()));
    source = std::move(*s);
    if (source->recorded_source() == "simulator") sim::CalibrateForSimulator(&config);
  } else {
    // The robot's sensors, stamped with a clock that never jumps.
    auto s = MakeLiveSource(&config, MonotonicWallClock::Get());
    if (!s.ok()) return Fail(std::string(s.status().message()));
    source = std::move(*s);
    live = true;
  }

  EngineOptions options;
  options.record_path = absl::GetFlag(FLAGS_record);
  options.config_yaml = config_yaml;
  options.speed = speed;
  options.source_is_wall_clock = (simulated && speed == 1.0) || live;
  options.idle_updates = live;
  // Pacing and publish stamps follow a clock that never steps, whatever the
  // source: a wall clock set back mid-run must not stall the simulator or a
  // replay (nor burst them when set forward).
  auto engine = Engine::Create(config, std::move(source), options, MonotonicWallClock::Get());
  if (!engine.ok()) return Fail(std::string(engine.status().message()));

  // The operator store: the fleet's registry (operator_store.kind: postgres),
  // the SQLite file named by `database`, else in memory.
  std::unique_ptr<identity::OperatorStoreInterface> operator_store;
  // The fleet registry's cache, when that is the store: others' enrollments
  // and deletions reach the tracks' gallery through it.
  std::function<int64_t()> fleet_changes;
  if (config.operator_store.kind == config::OperatorStoreKind::kPostgres) {
#if TETHER_HAVE_POSTGRES
    identity::CachingStoreOptions fleet;
    fleet.conninfo = config.operator_store.postgres.conninfo;
    fleet.cache_path = config.operator_store.postgres.cache;
    fleet.poll_interval = config.operator_store.postgres.poll_interval;
    auto opened = identity::CachingOperatorStore::Open(fleet);
    if (!opened.ok()) return Fail(absl::StrCat("operator_store: ", opened.status().message()));
    std::cout << "tetherd: operators: fleet registry, local cache " << fleet.cache_path << " ("
              << ((*opened)->connected() ? "connected" : "registry unreachable: serving the cache")
              << ")\n";
    identity::CachingOperatorStore* cache = opened->get();
    fleet_changes = [cache] { return cache->applied_seq(); };
    operator_store = std::move(*opened);
#else
    return Fail("operator_store.kind: postgres: this tetherd was built without libpq (libpq-dev)");
#endif
  } else if (config.operator_store.kind == config::OperatorStoreKind::kMemory ||
             config.database.empty()) {
    operator_store = std::make_unique<identity::InMemoryOperatorStore>();
  } else {
    auto opened = identity::SqliteOperatorStore::Open(config.database);
    if (!opened.ok()) return Fail(absl::StrCat("database: ", opened.status().message()));
    if ((*opened)->permissions_tightened()) {
      std::cerr << "tetherd: database: " << config.database
                << " was readable by others; its mode is now 0600\n";
    }
    operator_store = std::move(*opened);
  }
  identity::OperatorStoreInterface& operators = *operator_store;
  if (simulated && sim_operator) {
    // The simulated operator is enrolled (with the scene's identity
    // templates) and followed from the start, so a subscriber sees poses at once.
    identity::OperatorRecord record{kSimOperatorId, "Simulated operator", absl::Now(),
                                    sim_operator->face_templates, sim_operator->body_templates, {}};
    operators.Create(record).IgnoreError();
    (*engine)->SetTarget(identity::OperatorName(kSimOperatorId), record.face_templates,
                         record.body_templates);
  }

  // Perception for uploaded photos: every configured model is loaded and
  // checked now, so a missing or wrong model stops start-up, not a request.
  auto perception = perception::PerceptionPipeline::Create(config.perception, config.camera);
  if (!perception.ok()) return Fail(std::string(perception.status().message()));
  std::cout << "tetherd: perception " << (*perception)->Describe() << "\n";
  service::ImageAnalyser images(std::move(*perception));

  // Who may connect: TLS (mutual with a client CA) and bearer tokens.
  std::shared_ptr<grpc::ServerCredentials> credentials = grpc::InsecureServerCredentials();
  if (const config::TlsConfig& tls = config.service.tls; tls.enabled()) {
    grpc::SslServerCredentialsOptions ssl(
        tls.client_ca_file.empty() ? GRPC_SSL_DONT_REQUEST_CLIENT_CERTIFICATE
                                   : GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY);
    std::string cert, key, ca;
    for (auto [field, path, out] : {std::tuple{"cert_file", &tls.cert_file, &cert},
                                    std::tuple{"key_file", &tls.key_file, &key},
                                    std::tuple{"client_ca_file", &tls.client_ca_file, &ca}}) {
      if (path->empty()) continue;
      if (!ReadPem(*path, out)) {
        return Fail(absl::StrCat("service.tls.", field, ": cannot read a PEM file at ", *path));
      }
    }
    ssl.pem_key_cert_pairs.push_back({key, cert});
    ssl.pem_root_certs = ca;
    credentials = grpc::SslServerCredentials(ssl);
  } else if (!service::IsLoopbackAddress(config.service.listen)) {
    if (!config.service.allow_insecure_remote) {
      return Fail(absl::StrCat("service.listen: ", config.service.listen,
                               " is reachable from other hosts and TLS is off: set service.tls, "
                               "or service.allow_insecure_remote: true to accept that"));
    }
    std::cerr << "tetherd: WARNING: serving without TLS on " << config.service.listen
              << ": anyone on the network can watch, and with a token that travels in clear, "
                 "steer the robot\n";
  }

  // Held until tetherd exits; the kernel drops the request with the file.
  std::optional<CpuLatencyRequest> cpu_latency;
  if (config.service.cpu_wakeup_latency_us >= 0) {
    auto held = CpuLatencyRequest::Hold(config.service.cpu_wakeup_latency_us);
    if (held.ok()) {
      cpu_latency = std::move(*held);
      std::cout << "tetherd: service.cpu_wakeup_latency_us: CPUs wake within "
                << config.service.cpu_wakeup_latency_us << " us while tetherd runs (PM QoS)\n";
    } else {
      // A latency hint, not a reason to leave the robot without its service.
      std::cerr << "tetherd: WARNING: service.cpu_wakeup_latency_us: not applied: "
                << held.status().message() << "\n";
    }
  }

  service::ServiceOptions service_options;
  service_options.heavy_rpc_rate_hz = config.service.heavy_rpc_rate_hz;
  service_options.heavy_rpc_burst = config.service.heavy_rpc_burst;
  if (!config.service.tokens_file.empty()) {
    auto auth = service::TokenAuthorizer::FromFile(config.service.tokens_file);
    if (!auth.ok()) return Fail(std::string(auth.status().message()));
    service_options.auth = std::move(*auth);
    if (!config.service.tls.enabled()) {
      std::cerr << "tetherd: note: tokens without TLS travel in clear (loopback only here)\n";
    }
  }
  service_options.max_streams = config.service.max_streams;
  service_options.fanout_threads = config.service.fanout_threads;
  service_options.heartbeat = config.service.heartbeat;
  service_options.identity = config.identity;
  service::TrackerService tracker(engine->get(), &operators, service_options, &images);
  (*engine)->AddObserver(&tracker);

  // Keep the health proto's descriptor in the binary so reflection can serve it.
  (void)grpc::health::v1::HealthCheckRequest::descriptor();
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  // Unix sockets (listen unix:PATH, unix_socket): refuse one another process
  // listens on (gRPC would unlink it and take over its clients); a stale one
  // left by a killed tetherd is replaced.
  struct UnixSocket {
    std::string path;
    const char* field;
  };
  std::vector<UnixSocket> unix_sockets;
  const std::string listen_path = service::UnixSocketPath(config.service.listen);
  if (!listen_path.empty()) unix_sockets.push_back({listen_path, "service.listen"});
  if (!config.service.unix_socket.empty()) {
    unix_sockets.push_back({config.service.unix_socket, "service.unix_socket"});
  }
  for (const UnixSocket& socket : unix_sockets) {
    if (absl::Status s = service::CheckUnixSocketPath(socket.path, socket.field); !s.ok()) {
      return Fail(std::string(s.message()));
    }
  }
  grpc::ServerBuilder builder;
  int port = 0;
  builder.AddListeningPort(config.service.listen, credentials, &port);
  int unix_socket_port = 0;
  if (!config.service.unix_socket.empty()) {
    // Plaintext: it never leaves the host, and the file's mode says who may
    // connect; tokens, when configured, are checked as on `listen`.
    builder.AddListeningPort("unix:" + config.service.unix_socket,
                             grpc::InsecureServerCredentials(), &unix_socket_port);
  }
  // Bounded buffer memory and threads: a flood of clients gets
  // RESOURCE_EXHAUSTED, not the robot's memory.
  grpc::ResourceQuota quota("tetherd");
  quota.Resize(static_cast<size_t>(config.service.max_memory_bytes));
  quota.SetMaxThreads(config.service.max_threads);
  builder.SetResourceQuota(quota);
  builder.SetMaxReceiveMessageSize(config.service.max_message_bytes);
  builder.SetMaxSendMessageSize(config.service.max_message_bytes);
  if (config.service.keepalive > absl::ZeroDuration()) {
    // Pings only connections with calls: an idle channel holds no stream.
    auto ms = [](absl::Duration d) {
      return static_cast<int>(std::min<int64_t>(absl::ToInt64Milliseconds(d), INT32_MAX));
    };
    builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIME_MS, ms(config.service.keepalive));
    builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, ms(config.service.keepalive_timeout));
  }
  builder.RegisterService(&tracker);
  std::unique_ptr<grpc::Server> server = builder.BuildAndStart();
  if (server == nullptr || port == 0 ||
      (!config.service.unix_socket.empty() && unix_socket_port == 0)) {
    // gRPC starts all of its ports or none, and logs the reason above.
    if (server != nullptr) server->Shutdown();
    return Fail(config.service.unix_socket.empty()
                    ? absl::StrCat("listen: cannot serve on ", config.service.listen)
                    : absl::StrCat("service.listen, service.unix_socket: cannot serve on ",
                                   config.service.listen, " and unix:",
                                   config.service.unix_socket, " (gRPC's reason is above)"));
  }
  for (const UnixSocket& socket : unix_sockets) {
    // Who may connect: connecting needs write permission on the file.
    if (absl::Status s = service::SetUnixSocketMode(socket.path, config.service.unix_socket_mode);
        !s.ok()) {
      server->Shutdown();
      return Fail(std::string(s.message()));
    }
  }
  server->GetHealthCheckService()->SetServingStatus(true);
  server->GetHealthCheckService()->SetServingStatus(v1::Tracker::service_full_name(), true);
  (*engine)->Start();
  const std::string mode = absl::StrFormat("mode %04o", config.service.unix_socket_mode);
  std::cout << "tetherd: serving tether.v1 on " << config.service.listen << " ("
            << (listen_path.empty() ? absl::StrCat("port ", port) : mode)
            << ", source " << (*engine)->Status().source << ")"
            << (config.service.unix_socket.empty()
                    ? ""
                    : absl::StrCat(" and unix:", config.service.unix_socket, " (", mode, ")"))
            << std::endl;

  // Shutdown: on a signal, or when the source ends with --exit_when_done.
  std::atomic<bool> stopping{false};
  std::thread done_watcher;
  if (absl::GetFlag(FLAGS_exit_when_done)) {
    done_watcher = std::thread([&] {
      while (!stopping && !(*engine)->finished()) absl::SleepFor(absl::Milliseconds(20));
      if (!stopping) kill(getpid(), SIGTERM);
    });
  }
  std::thread gallery_watcher;
  if (fleet_changes) {
    gallery_watcher = std::thread([&] {
      int64_t seen = fleet_changes();
      while (!stopping) {
        absl::SleepFor(absl::Milliseconds(100));
        const int64_t now = fleet_changes();
        if (now != seen) {
          seen = now;
          tracker.RefreshGallery();
        }
      }
    });
  }
  int signal_number = 0;
  sigwait(&signals, &signal_number);
  std::cout << "tetherd: shutting down (" << (signal_number == SIGINT ? "SIGINT" : "SIGTERM") << ")"
            << std::endl;
  stopping = true;
  server->GetHealthCheckService()->SetServingStatus(false);
  server->GetHealthCheckService()->SetServingStatus(v1::Tracker::service_full_name(), false);
  tracker.FinishAllStreams();
  server->Shutdown(std::chrono::system_clock::now() + std::chrono::milliseconds(1000));
  (*engine)->Stop();
  if (done_watcher.joinable()) done_watcher.join();
  if (gallery_watcher.joinable()) gallery_watcher.join();
  server->Wait();
  return 0;
}

}  // namespace
}  // namespace tether

int main(int argc, char** argv) { return tether::Main(argc, argv); }
