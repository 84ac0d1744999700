// Recordings with hostile values (docs/reliability.md): a simulator recording
// whose records are mutated at random, through protobuf reflection, into NaN,
// infinite, huge, negative and out-of-range numbers, extreme timestamps,
// duplicated or emptied repeated fields, then replayed through the engine
// with either estimator. Whatever the file holds, the engine must finish and
// publish only finite estimates with symmetric, positive semi-definite
// covariances. Seeds are printed; TETHER_HOSTILE_SEED=N runs only that one,
// TETHER_HOSTILE_SEEDS=N the first N (24 by default).

#include <cmath>
#include <cstdlib>
#include <cstdio>
#include <functional>
#include <future>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "Eigen/Eigenvalues"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "google/protobuf/descriptor.h"
#include "google/protobuf/message.h"
#include "google/protobuf/reflection.h"
#include "google/protobuf/util/message_differencer.h"
#include "gtest/gtest.h"
#include "server/engine/engine.h"
#include "server/recording/recording.h"
#include "server/sim/simulator.h"

namespace tether {
namespace {

using google::protobuf::FieldDescriptor;
using google::protobuf::Message;
using google::protobuf::Reflection;

config::TetherConfig SimConfig(double duration_s, config::Estimator estimator) {
  config::TetherConfig c = config::DefaultConfig();
  c.simulator.duration_s = duration_s;
  c.simulator.seed = 11;
  c.tracking.estimator = estimator;
  sim::CalibrateForSimulator(&c);
  return c;
}

// Collects every output and checks it as it comes (on the engine thread).
class CheckingObserver : public EngineObserver {
 public:
  void OnTarget(const TargetEstimate& e) override {
    absl::MutexLock lock(&mu_);
    ++targets_;
    if (e.position) CheckGaussian(*e.position, "target position");
    if (e.velocity) CheckGaussian(*e.velocity, "target velocity");
    if (e.odom_position) CheckGaussian(*e.odom_position, "target odom_position");
    if (e.odom_velocity && !e.odom_velocity->allFinite()) Fail("target odom_velocity not finite");
    if (!(e.identity_confidence >= 0.0 && e.identity_confidence <= 1.0)) {
      Fail(absl::StrCat("identity_confidence ", e.identity_confidence));
    }
    for (const SourceFix& s : e.sources) {
      CheckGaussian(s.estimate, "source fix");
      if (s.mahalanobis_squared && !(*s.mahalanobis_squared >= 0.0)) {
        Fail(absl::StrCat("mahalanobis_squared ", *s.mahalanobis_squared));
      }
    }
  }
  void OnTrackChanges(const std::vector<TrackEstimate>& changes) override {
    absl::MutexLock lock(&mu_);
    for (const TrackEstimate& t : changes) {
      CheckGaussian(t.position, absl::StrCat("track ", t.id, " position"));
      if (!t.velocity.allFinite()) Fail(absl::StrCat("track ", t.id, " velocity not finite"));
      if (!(t.identity_confidence >= 0.0 && t.identity_confidence <= 1.0)) {
        Fail(absl::StrCat("track ", t.id, " identity_confidence ", t.identity_confidence));
      }
    }
  }
  std::vector<std::string> failures() {
    absl::MutexLock lock(&mu_);
    return failures_;
  }
  int targets() {
    absl::MutexLock lock(&mu_);
    return targets_;
  }

 private:
  void CheckGaussian(const models::Gaussian2& g, const std::string& what)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    if (!g.mean.allFinite() || !g.cov.allFinite()) {
      Fail(absl::StrCat(what, " not finite: mean (", g.mean.x(), ", ", g.mean.y(), ")"));
      return;
    }
    const double scale = std::max(1.0, g.cov.cwiseAbs().maxCoeff());
    if (std::abs(g.cov(0, 1) - g.cov(1, 0)) > 1e-9 * scale) {
      Fail(absl::StrCat(what, " covariance not symmetric: xy ", g.cov(0, 1), ", yx ", g.cov(1, 0)));
    }
    const Eigen::Vector2d ev =
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(g.cov, Eigen::EigenvaluesOnly)
            .eigenvalues();
    if (ev.minCoeff() < -1e-9 * scale) {
      Fail(absl::StrCat(what, " covariance not PSD: eigenvalues ", ev.x(), ", ", ev.y()));
    }
  }
  void Fail(std::string what) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    if (failures_.size() < 10) failures_.push_back(std::move(what));
  }
  absl::Mutex mu_;
  std::vector<std::string> failures_ ABSL_GUARDED_BY(mu_);
  int targets_ ABSL_GUARDED_BY(mu_) = 0;
};

// A simulator recording of `duration_s`, as records.
std::vector<v1::LogRecord> SimulatorRecords(const config::TetherConfig& c, const std::string& tag) {
  const std::string path = ::testing::TempDir() + "/hostile_base" + tag + ".tlog";
  auto source = MakeSimulatorSource(c, absl::FromUnixSeconds(1700000000));
  EXPECT_TRUE(source.ok()) << source.status();
  const std::optional<TargetChange> op = (*source)->SimulatedOperator();
  EngineOptions options;
  options.speed = 0;
  options.record_path = path;
  auto engine = Engine::Create(c, std::move(*source), options);
  EXPECT_TRUE(engine.ok()) << engine.status();
  if (op) (*engine)->SetTarget(op->operator_name, op->face_templates, op->body_templates);
  (*engine)->Start();
  (*engine)->WaitUntilFinished();
  (*engine)->Stop();
  auto records = recording::ReadAll(path);
  EXPECT_TRUE(records.ok()) << records.status();
  std::remove(path.c_str());
  return records.ok() ? *records : std::vector<v1::LogRecord>{};
}

// A numeric leaf: a field of `message`, or one element of it when repeated.
struct Leaf {
  Message* message;
  const FieldDescriptor* field;
  int index;  // -1: singular
};

void CollectLeaves(Message* m, std::vector<Leaf>* leaves,
                   std::vector<std::pair<Message*, const FieldDescriptor*>>* repeated) {
  const Reflection* r = m->GetReflection();
  const auto* d = m->GetDescriptor();
  for (int i = 0; i < d->field_count(); ++i) {
    const FieldDescriptor* f = d->field(i);
    if (f->is_repeated()) {
      const int n = r->FieldSize(*m, f);
      if (f->cpp_type() == FieldDescriptor::CPPTYPE_MESSAGE) {
        repeated->push_back({m, f});
        for (int k = 0; k < n; ++k) {
          CollectLeaves(r->MutableRepeatedMessage(m, f, k), leaves, repeated);
        }
      } else {
        repeated->push_back({m, f});
        for (int k = 0; k < n; ++k) leaves->push_back({m, f, k});
      }
      continue;
    }
    if (f->cpp_type() == FieldDescriptor::CPPTYPE_MESSAGE) {
      // Into set submessages only: a oneof's other cases stay unset. Times
      // are shifted as a whole (ShiftTime); invalid ones are their own test.
      if (f->message_type()->full_name() == "google.protobuf.Timestamp") continue;
      if (r->HasField(*m, f)) CollectLeaves(r->MutableMessage(m, f), leaves, repeated);
      continue;
    }
    if (f->cpp_type() == FieldDescriptor::CPPTYPE_STRING) continue;  // ids: see below
    if (f->containing_oneof() && !r->HasField(*m, f)) continue;
    leaves->push_back({m, f, -1});
  }
}

template <typename T>
T Pick(std::mt19937_64& rng, const std::vector<T>& values) {
  return values[std::uniform_int_distribution<size_t>(0, values.size() - 1)(rng)];
}

void SetHostile(const Leaf& leaf, std::mt19937_64& rng) {
  const Reflection* r = leaf.message->GetReflection();
  const FieldDescriptor* f = leaf.field;
  const double inf = std::numeric_limits<double>::infinity();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const std::vector<double> doubles = {nan, inf, -inf, 1e308, -1e308, 1e12, -1e12, 0.0,
                                       -1.0, 1e-320, 3.0e9, -0.0};
  const std::vector<int64_t> ints = {std::numeric_limits<int64_t>::max(),
                                     std::numeric_limits<int64_t>::min(), -1, 0,
                                     253402300800 /* year 10000 */, -62135596801 /* year 0 */,
                                     1 << 30};
  const bool rep = leaf.index >= 0;
  switch (f->cpp_type()) {
    case FieldDescriptor::CPPTYPE_DOUBLE: {
      const double v = Pick(rng, doubles);
      rep ? r->SetRepeatedDouble(leaf.message, f, leaf.index, v) : r->SetDouble(leaf.message, f, v);
      break;
    }
    case FieldDescriptor::CPPTYPE_FLOAT: {
      const float v = static_cast<float>(Pick(rng, doubles));
      rep ? r->SetRepeatedFloat(leaf.message, f, leaf.index, v) : r->SetFloat(leaf.message, f, v);
      break;
    }
    case FieldDescriptor::CPPTYPE_INT64: {
      const int64_t v = Pick(rng, ints);
      rep ? r->SetRepeatedInt64(leaf.message, f, leaf.index, v) : r->SetInt64(leaf.message, f, v);
      break;
    }
    case FieldDescriptor::CPPTYPE_UINT64: {
      const uint64_t v = static_cast<uint64_t>(Pick(rng, ints));
      rep ? r->SetRepeatedUInt64(leaf.message, f, leaf.index, v)
          : r->SetUInt64(leaf.message, f, v);
      break;
    }
    case FieldDescriptor::CPPTYPE_INT32: {
      const int32_t v = static_cast<int32_t>(Pick(rng, ints) & 0xffffffff);
      const int32_t w = Pick(rng, std::vector<int32_t>{v, std::numeric_limits<int32_t>::max(),
                                                       std::numeric_limits<int32_t>::min(), -1,
                                                       1000000000, 999999999});
      rep ? r->SetRepeatedInt32(leaf.message, f, leaf.index, w) : r->SetInt32(leaf.message, f, w);
      break;
    }
    case FieldDescriptor::CPPTYPE_UINT32: {
      const uint32_t v = static_cast<uint32_t>(Pick(rng, ints));
      rep ? r->SetRepeatedUInt32(leaf.message, f, leaf.index, v)
          : r->SetUInt32(leaf.message, f, v);
      break;
    }
    case FieldDescriptor::CPPTYPE_BOOL: {
      const bool v = rep ? !r->GetRepeatedBool(*leaf.message, f, leaf.index)
                         : !r->GetBool(*leaf.message, f);
      rep ? r->SetRepeatedBool(leaf.message, f, leaf.index, v) : r->SetBool(leaf.message, f, v);
      break;
    }
    case FieldDescriptor::CPPTYPE_ENUM: {
      // Open enums: unknown numbers are kept.
      const int v = Pick(rng, std::vector<int>{-1, 0, 99, 1 << 20});
      rep ? r->SetRepeatedEnumValue(leaf.message, f, leaf.index, v)
          : r->SetEnumValue(leaf.message, f, v);
      break;
    }
    default:
      break;
  }
}

// Moves a record's time (and its arrival time) by a valid but hostile step:
// a pause, decades ahead, or back in time.
void ShiftTime(v1::LogRecord* record, std::mt19937_64& rng) {
  const int64_t step = Pick(rng, std::vector<int64_t>{1, 3600, 86400, 30LL * 365 * 86400, -3600,
                                                      -10LL * 365 * 86400});
  record->mutable_time()->set_seconds(record->time().seconds() + step);
  if (record->has_arrival_time()) {
    record->mutable_arrival_time()->set_seconds(record->arrival_time().seconds() + step);
  }
}

// Mutates a copy of `base`: about one record in `every` gets one to three
// hostile values, or a repeated field duplicated many times or emptied.
std::vector<v1::LogRecord> Mutate(const std::vector<v1::LogRecord>& base, uint64_t seed,
                                  int every) {
  std::mt19937_64 rng(seed);
  std::vector<v1::LogRecord> out = base;
  for (v1::LogRecord& record : out) {
    if (std::uniform_int_distribution<int>(0, every - 1)(rng) != 0) continue;
    const int changes = std::uniform_int_distribution<int>(1, 3)(rng);
    for (int c = 0; c < changes; ++c) {
      std::vector<Leaf> leaves;
      std::vector<std::pair<Message*, const FieldDescriptor*>> repeated;
      CollectLeaves(&record, &leaves, &repeated);
      const int kind = std::uniform_int_distribution<int>(0, 11)(rng);
      if (kind == 2 && !record.has_header()) {
        ShiftTime(&record, rng);
      } else if (kind == 0 && !repeated.empty()) {
        auto [m, f] = Pick(rng, repeated);
        const Reflection* r = m->GetReflection();
        const int n = r->FieldSize(*m, f);
        if (n == 0 || std::uniform_int_distribution<int>(0, 1)(rng) == 0) {
          r->ClearField(m, f);
        } else if (f->cpp_type() == FieldDescriptor::CPPTYPE_MESSAGE) {
          const int copies = Pick(rng, std::vector<int>{1, 7, 64, 300});
          for (int k = 0; k < copies; ++k) r->AddMessage(m, f)->CopyFrom(r->GetRepeatedMessage(*m, f, 0));
        } else if (f->cpp_type() == FieldDescriptor::CPPTYPE_FLOAT) {
          // An embedding of another length.
          const int extra = Pick(rng, std::vector<int>{1, 128, 5000});
          for (int k = 0; k < extra; ++k) r->AddFloat(m, f, 0.01f * k);
        }
      } else if (kind == 1) {
        // Another sensor id, or none.
        const auto* d = record.GetDescriptor();
        for (int i = 0; i < d->field_count(); ++i) {
          const FieldDescriptor* f = d->field(i);
          if (f->cpp_type() != FieldDescriptor::CPPTYPE_MESSAGE ||
              !record.GetReflection()->HasField(record, f)) {
            continue;
          }
          Message* sub = record.GetReflection()->MutableMessage(&record, f);
          const FieldDescriptor* id = sub->GetDescriptor()->FindFieldByName("sensor_id");
          if (id != nullptr && id->cpp_type() == FieldDescriptor::CPPTYPE_STRING) {
            sub->GetReflection()->SetString(sub, id, Pick(rng, std::vector<std::string>{
                                                              "", "no-such-sensor", "uwb2"}));
          }
        }
      } else if (!leaves.empty()) {
        SetHostile(Pick(rng, leaves), rng);
      }
    }
  }
  return out;
}

// What Mutate changed, record by record (the first `max_records`), for a
// failure's message.
std::string DescribeDamage(const std::vector<v1::LogRecord>& base,
                           const std::vector<v1::LogRecord>& damaged, int max_records = 40) {
  std::string out;
  int shown = 0;
  for (size_t i = 0; i < base.size() && shown < max_records; ++i) {
    std::string diff;
    google::protobuf::util::MessageDifferencer d;
    d.ReportDifferencesToString(&diff);
    if (d.Compare(base[i], damaged[i])) continue;
    if (diff.size() > 400) diff = diff.substr(0, 400) + "...\n";
    absl::StrAppend(&out, "  record ", i, ":\n", diff);
    ++shown;
  }
  return out;
}

struct ReplayOutcome {
  std::vector<std::string> failures;  // broken invariants, refusals; empty = fine
  int targets = 0;                    // target estimates published
};

// Replays `records` through an engine at full speed and checks every output.
// A replay that does not finish within 60 s aborts the test binary: a hung
// engine thread cannot be joined.
ReplayOutcome Replay(const config::TetherConfig& c, const std::vector<v1::LogRecord>& records) {
  ReplayOutcome out;
  auto source = MakeReplaySource(records, "hostile.tlog");
  // Every time stays in the valid range, so nothing may be refused.
  if (!source.ok()) {
    out.failures.push_back(absl::StrCat("refused: ", source.status().ToString()));
    return out;
  }
  EngineOptions options;
  options.speed = 0;
  auto engine = Engine::Create(c, std::move(*source), options);
  if (!engine.ok()) {
    out.failures.push_back(absl::StrCat("engine: ", engine.status().ToString()));
    return out;
  }
  CheckingObserver observer;
  (*engine)->AddObserver(&observer);
  (*engine)->Start();
  auto done = std::async(std::launch::async, [&] { (*engine)->WaitUntilFinished(); });
  if (done.wait_for(std::chrono::seconds(60)) != std::future_status::ready) {
    ADD_FAILURE() << "the engine did not finish the replay within 60 s";
    std::abort();
  }
  (*engine)->Stop();
  out.failures = observer.failures();
  if (!(*engine)->Status().finished) out.failures.push_back("not finished");
  out.targets = observer.targets();
  return out;
}

// The damaged records that a failure needs: each is restored to the
// simulator's in turn and stays restored if the replay still fails.
std::vector<v1::LogRecord> MinimalDamage(const config::TetherConfig& c,
                                         const std::vector<v1::LogRecord>& base,
                                         std::vector<v1::LogRecord> damaged) {
  google::protobuf::util::MessageDifferencer same;
  for (bool restored = true; restored;) {  // until a pass restores nothing
    restored = false;
    for (size_t i = 0; i < base.size(); ++i) {
      if (same.Compare(base[i], damaged[i])) continue;
      v1::LogRecord kept = damaged[i];
      damaged[i] = base[i];
      if (Replay(c, damaged).failures.empty()) {
        damaged[i] = std::move(kept);
      } else {
        restored = true;
      }
    }
  }
  return damaged;
}

// The checks themselves catch what they are for.
TEST(CheckingObserverTest, CatchesNonFiniteAndIndefiniteEstimates) {
  CheckingObserver good;
  TargetEstimate e;
  e.position = models::Gaussian2{Eigen::Vector2d(1, 2), Eigen::Matrix2d::Identity()};
  good.OnTarget(e);
  EXPECT_TRUE(good.failures().empty());

  CheckingObserver nan;
  e.position->mean.x() = std::numeric_limits<double>::quiet_NaN();
  nan.OnTarget(e);
  EXPECT_EQ(nan.failures().size(), 1u);

  CheckingObserver indefinite;
  e.position->mean.x() = 1;
  e.position->cov << 1, 2, 2, 1;  // eigenvalues 3 and -1
  indefinite.OnTarget(e);
  ASSERT_EQ(indefinite.failures().size(), 1u);
  EXPECT_NE(indefinite.failures()[0].find("not PSD"), std::string::npos);

  CheckingObserver track;
  TrackEstimate t;
  t.position = models::Gaussian2{Eigen::Vector2d(1, 2), Eigen::Matrix2d::Identity()};
  t.velocity.y() = std::numeric_limits<double>::infinity();
  track.OnTrackChanges({t});
  EXPECT_EQ(track.failures().size(), 1u);
}

class HostileReplayTest : public ::testing::TestWithParam<config::Estimator> {};

TEST_P(HostileReplayTest, EngineStaysFiniteAndFinishes) {
  const config::TetherConfig c = SimConfig(4, GetParam());
  const std::vector<v1::LogRecord> base =
      SimulatorRecords(c, std::to_string(static_cast<int>(GetParam())));
  ASSERT_GT(base.size(), 300u);
  // The untouched recording: the checks hold and estimates come out.
  const ReplayOutcome untouched = Replay(c, base);
  ASSERT_TRUE(untouched.failures.empty()) << absl::StrJoin(untouched.failures, "\n");
  const int unmutated = untouched.targets;
  EXPECT_GT(unmutated, 150) << "the untouched recording should give estimates";
  std::vector<uint64_t> seeds;
  if (const char* s = std::getenv("TETHER_HOSTILE_SEED"); s != nullptr && *s) {
    seeds.push_back(std::strtoull(s, nullptr, 10));
  } else {
    const char* n = std::getenv("TETHER_HOSTILE_SEEDS");  // more seeds, by hand
    const uint64_t count = n != nullptr && *n ? std::strtoull(n, nullptr, 10) : 24;
    for (uint64_t i = 1; i <= count; ++i) seeds.push_back(i);
  }
  int replays = 0, estimates = 0;
  for (uint64_t seed : seeds) {
    // Dense (every 4th record) and sparse (every 40th) damage.
    for (int every : {4, 40}) {
      const std::string what = absl::StrCat("seed ", seed, ", every ", every,
                                            " (TETHER_HOSTILE_SEED=", seed, ")");
      SCOPED_TRACE(what);
      const std::vector<v1::LogRecord> damaged = Mutate(base, seed, every);
      const ReplayOutcome outcome = Replay(c, damaged);
      estimates += outcome.targets;
      ++replays;
      if (!outcome.failures.empty()) {
        ADD_FAILURE() << what << ":\n  " << absl::StrJoin(outcome.failures, "\n  ")
                      << "\nthe damage it needs, as differences from the simulator's records:\n"
                      << DescribeDamage(base, MinimalDamage(c, base, damaged));
        return;
      }
    }
  }
  // The damaged recordings still drive the engine: most of their records are fine.
  EXPECT_GT(estimates, replays * unmutated / 4);
  std::printf("%d damaged replays, %d target estimates (%d from the untouched recording)\n",
              replays, estimates, unmutated);
}

// Times no sensor stamps are refused before the replay starts, naming the
// record and the field.
TEST(HostileReplayTest, InvalidTimesAreRefusedByRecord) {
  const config::TetherConfig c = SimConfig(1, config::Estimator::kTracker);
  std::vector<v1::LogRecord> base = SimulatorRecords(c, "times");
  ASSERT_GT(base.size(), 20u);
  struct Case {
    std::function<void(v1::LogRecord*)> damage;
    std::string message;
  };
  const std::vector<Case> cases = {
      {[](v1::LogRecord* r) { r->mutable_time()->set_nanos(1000000000); },
       "record 10: time.nanos: 1000000000 is outside [0, 999999999]"},
      {[](v1::LogRecord* r) { r->mutable_time()->set_nanos(-1); },
       "record 10: time.nanos: -1 is outside"},
      {[](v1::LogRecord* r) { r->mutable_time()->set_seconds(253402300800); },
       "record 10: time: 253402300800 s after 1970 (10000-01-01T00:00:00Z) is outside "
       "1970-01-01 to 2200-01-01"},
      {[](v1::LogRecord* r) { r->mutable_time()->set_seconds(std::numeric_limits<int64_t>::max()); },
       "record 10: time: 9223372036854775807 s after 1970"},
      {[](v1::LogRecord* r) { r->mutable_time()->set_seconds(-1); },
       "record 10: time: -1 s after 1970 (1969-12-31T23:59:59Z) is outside"},
      {[](v1::LogRecord* r) { r->mutable_arrival_time()->set_seconds(7258118400); },
       "record 10: arrival_time: 7258118400 s after 1970 (2200-01-01T00:00:00Z) is outside"},
  };
  for (const Case& k : cases) {
    std::vector<v1::LogRecord> records = base;
    k.damage(&records[10]);
    auto source = MakeReplaySource(records, "hostile.tlog");
    ASSERT_FALSE(source.ok()) << k.message;
    EXPECT_EQ(source.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_NE(source.status().message().find("hostile.tlog: " + k.message), std::string::npos)
        << source.status();
  }
  // The header's start time too.
  ASSERT_TRUE(base[0].has_header());
  base[0].mutable_header()->mutable_start_time()->set_nanos(-5);
  auto source = MakeReplaySource(base, "hostile.tlog");
  ASSERT_FALSE(source.ok());
  EXPECT_NE(source.status().message().find("record 0: header.start_time.nanos: -5"),
            std::string::npos)
      << source.status();
}

INSTANTIATE_TEST_SUITE_P(Estimators, HostileReplayTest,
                         ::testing::Values(config::Estimator::kTracker,
                                           config::Estimator::kPerFrame),
                         [](const ::testing::TestParamInfo<config::Estimator>& param_info) {
                           return param_info.param == config::Estimator::kTracker ? "Tracker"
                                                                            : "PerFrame";
                         });

}  // namespace
}  // namespace tether
