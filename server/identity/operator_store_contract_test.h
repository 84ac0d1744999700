#pragma once
// The contract every OperatorStoreInterface keeps, written once as a
// type-parameterised GoogleTest suite and instantiated by each store's test
// file (sqlite_operator_store_test.cc: in memory and SQLite;
// postgres_operator_store_test.cc: PostgreSQL and the caching store in front
// of it).
//
// The type parameter is an environment: a GoogleTest fixture (its SetUp may
// skip the test, e.g. without a PostgreSQL server) with
//   static constexpr const char* kName;              // in the test's name
//   std::unique_ptr<OperatorStoreInterface> MakeStore();  // nullptr after ADD_FAILURE

#include <algorithm>
#include <memory>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/identity/operator_store.h"
#include "server/identity/operator_store_test_util.h"

namespace tether::identity {

// Names the instantiations after Env::kName.
class ContractEnvNames {
 public:
  template <typename Env>
  static std::string GetName(int) {
    return Env::kName;
  }
};

template <typename Env>
class OperatorStoreContractTest : public Env {
 protected:
  void SetUp() override {
    Env::SetUp();
    if (this->IsSkipped() || this->HasFatalFailure()) return;
    store_ = this->MakeStore();
    ASSERT_NE(store_, nullptr);
  }
  void TearDown() override {
    store_.reset();
    Env::TearDown();
  }
  std::unique_ptr<OperatorStoreInterface> store_;
};

TYPED_TEST_SUITE_P(OperatorStoreContractTest);

TYPED_TEST_P(OperatorStoreContractTest, CreateGetListDelete) {
  OperatorStoreInterface& store = *this->store_;
  ASSERT_TRUE(store.Create(Op("carol", "Carol")).ok());
  ASSERT_TRUE(store.Create(Op("alice", "Alice")).ok());
  ASSERT_TRUE(store.Create(Op("bob", "Bob")).ok());
  EXPECT_EQ(store.Create(Op("bob", "Bob 2")).code(), absl::StatusCode::kAlreadyExists);
  EXPECT_EQ(store.Get("bob")->display_name, "Bob");
  EXPECT_THAT(Ids(store.List("", 2)), ::testing::ElementsAre("alice", "bob"));
  EXPECT_THAT(Ids(store.List("bob", 2)), ::testing::ElementsAre("carol"));
  ASSERT_TRUE(store.Delete("bob").ok());
  EXPECT_EQ(store.Get("bob").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store.Delete("bob").code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(Ids(store.List("", 10)), ::testing::ElementsAre("alice", "carol"));
}

TYPED_TEST_P(OperatorStoreContractTest, ListPagesInIdOrder) {
  OperatorStoreInterface& store = *this->store_;
  std::vector<std::string> ids = {"b", "a-2", "a", "a0", "z9", "m-m", "a-10", "ab", "c", "y"};
  std::shuffle(ids.begin(), ids.end(), std::mt19937(7));
  for (const auto& id : ids) ASSERT_TRUE(store.Create(Op(id)).ok()) << id;
  std::sort(ids.begin(), ids.end());

  std::vector<std::string> paged;
  std::string after;
  for (int pages = 0; pages < 10; ++pages) {
    std::vector<OperatorRecord> page = store.List(after, 3);
    EXPECT_LE(page.size(), 3u);
    if (page.empty()) break;
    for (const auto& r : page) paged.push_back(r.id);
    after = page.back().id;
  }
  EXPECT_EQ(paged, ids);
  EXPECT_TRUE(store.List("", 0).empty());
  EXPECT_TRUE(store.List("z9", 5).empty());
  // Strictly after, also for an `after` that is not an id.
  EXPECT_THAT(Ids(store.List("a0", 2)), ::testing::ElementsAre("ab", "b"));
  EXPECT_THAT(Ids(store.List("a1", 2)), ::testing::ElementsAre("ab", "b"));
}

TYPED_TEST_P(OperatorStoreContractTest, DuplicateCreateKeepsTheFirst) {
  OperatorStoreInterface& store = *this->store_;
  ASSERT_TRUE(store.Create(Op("dana", "Dana", {{1, 0}})).ok());
  absl::Status s = store.Create(Op("dana", "Impostor", {{0, 1}, {0, 1}}, {{1}}, {"img"}));
  EXPECT_EQ(s.code(), absl::StatusCode::kAlreadyExists);
  EXPECT_THAT(s.message(), ::testing::HasSubstr("dana"));
  auto got = store.Get("dana");
  ASSERT_TRUE(got.ok()) << got.status();
  EXPECT_EQ(got->display_name, "Dana");
  EXPECT_THAT(got->face_templates, ::testing::ElementsAre(std::vector<float>{1, 0}));
  EXPECT_TRUE(got->body_templates.empty());
  EXPECT_TRUE(got->images.empty());
}

TYPED_TEST_P(OperatorStoreContractTest, MissingOperatorIsNotFound) {
  OperatorStoreInterface& store = *this->store_;
  EXPECT_EQ(store.Get("nobody").status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(store.Get("nobody").status().message(), ::testing::HasSubstr("nobody"));
  EXPECT_EQ(store.Delete("nobody").code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store.AddTemplates("nobody", {{1}}, {{2}}, {"x"}).code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(store.List("", 10).empty());
}

TYPED_TEST_P(OperatorStoreContractTest, CreateKeepsEverythingExactly) {
  OperatorStoreInterface& store = *this->store_;
  OperatorRecord r = Op("erin", "Erin \"E\" O'Neil", {{0.6f, -0.8f}, {}}, {{1e-30f, 3.5f, -0.0f}},
                        {std::string("\x00\xff\xd8 jpeg", 8), ""});
  r.create_time = absl::FromUnixNanos(1700000000123456789);
  ASSERT_TRUE(store.Create(r).ok());
  ASSERT_TRUE(store.Get("erin").ok());
  ASSERT_EQ(store.List("", 1).size(), 1u);
  for (const OperatorRecord& got : {*store.Get("erin"), store.List("", 1).at(0)}) {
    EXPECT_EQ(got.id, r.id);
    EXPECT_EQ(got.display_name, r.display_name);
    EXPECT_EQ(got.create_time, r.create_time);
    EXPECT_EQ(got.face_templates, r.face_templates);
    EXPECT_EQ(got.body_templates, r.body_templates);
    EXPECT_EQ(got.images, r.images);
  }
}

TYPED_TEST_P(OperatorStoreContractTest, AddTemplatesAppendsInOrder) {
  OperatorStoreInterface& store = *this->store_;
  ASSERT_TRUE(store.Create(Op("fay", "Fay", {{1}})).ok());
  ASSERT_TRUE(store.AddTemplates("fay", {{2}, {3}}, {{10}}, {"i0"}).ok());
  ASSERT_TRUE(store.AddTemplates("fay", {}, {}, {}).ok());
  ASSERT_TRUE(store.AddTemplates("fay", {{4}}, {{11}, {12}}, {"i1", "i2"}).ok());
  auto got = store.Get("fay");
  ASSERT_TRUE(got.ok()) << got.status();
  using V = std::vector<float>;
  EXPECT_THAT(got->face_templates, ::testing::ElementsAre(V{1}, V{2}, V{3}, V{4}));
  EXPECT_THAT(got->body_templates, ::testing::ElementsAre(V{10}, V{11}, V{12}));
  EXPECT_THAT(got->images, ::testing::ElementsAre("i0", "i1", "i2"));
}

TYPED_TEST_P(OperatorStoreContractTest, DeleteForgetsTemplates) {
  OperatorStoreInterface& store = *this->store_;
  ASSERT_TRUE(store.Create(Op("gus", "Gus", {{1}}, {{2}}, {"photo"})).ok());
  ASSERT_TRUE(store.AddTemplates("gus", {{3}}, {}, {"photo2"}).ok());
  ASSERT_TRUE(store.Delete("gus").ok());
  ASSERT_TRUE(store.Create(Op("gus", "Gus again")).ok());
  auto got = store.Get("gus");
  ASSERT_TRUE(got.ok()) << got.status();
  EXPECT_EQ(got->display_name, "Gus again");
  EXPECT_TRUE(got->face_templates.empty());
  EXPECT_TRUE(got->body_templates.empty());
  EXPECT_TRUE(got->images.empty());
}

TYPED_TEST_P(OperatorStoreContractTest, ConcurrentUseIsSafe) {
  OperatorStoreInterface& store = *this->store_;
  constexpr int kThreads = 4;
  constexpr int kEach = 6;
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([&store, t] {
      for (int i = 0; i < kEach; ++i) {
        const std::string id = absl::StrCat("t", t, "-", i);
        EXPECT_TRUE(store.Create(Op(id)).ok());
        EXPECT_TRUE(store.AddTemplates(id, {{float(t), float(i)}}, {}, {}).ok());
        EXPECT_TRUE(store.Get(id).ok());
        store.List("", 5);
      }
    });
  }
  for (auto& th : threads) th.join();
  std::vector<OperatorRecord> all = store.List("", 1000);
  ASSERT_EQ(all.size(), size_t{kThreads * kEach});
  for (const auto& r : all) EXPECT_EQ(r.face_templates.size(), 1u) << r.id;
}

REGISTER_TYPED_TEST_SUITE_P(OperatorStoreContractTest, CreateGetListDelete, ListPagesInIdOrder,
                            DuplicateCreateKeepsTheFirst, MissingOperatorIsNotFound,
                            CreateKeepsEverythingExactly, AddTemplatesAppendsInOrder,
                            DeleteForgetsTemplates, ConcurrentUseIsSafe);

}  // namespace tether::identity
