#include "server/identity/operator_store.h"

#include "gtest/gtest.h"

namespace tether::identity {
namespace {

TEST(OperatorIdTest, ValidatesAndNamesTheField) {
  EXPECT_TRUE(ValidateOperatorId("alice-2", "operator_id").ok());
  for (const char* bad : {"", "2alice", "Alice", "al ice", "al_ice"}) {
    absl::Status s = ValidateOperatorId(bad, "operator_id");
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << bad;
    EXPECT_NE(s.message().find("operator_id"), std::string::npos) << s;
  }
  EXPECT_FALSE(ValidateOperatorId(std::string(64, 'a'), "x").ok());
  EXPECT_EQ(*ParseOperatorName("operators/bob", "name"), "bob");
  EXPECT_FALSE(ParseOperatorName("bob", "name").ok());
  EXPECT_FALSE(ParseOperatorName("operators/", "name").ok());
}

TEST(InMemoryOperatorStoreTest, CreateGetListDelete) {
  InMemoryOperatorStore store;
  ASSERT_TRUE(store.Create({"carol", "Carol", absl::UnixEpoch(), {}, {}, {}}).ok());
  ASSERT_TRUE(store.Create({"alice", "Alice", absl::UnixEpoch(), {}, {}, {}}).ok());
  ASSERT_TRUE(store.Create({"bob", "Bob", absl::UnixEpoch(), {}, {}, {}}).ok());
  EXPECT_EQ(store.Create({"bob", "Bob 2", absl::UnixEpoch(), {}, {}, {}}).code(),
            absl::StatusCode::kAlreadyExists);
  EXPECT_EQ(store.Get("bob")->display_name, "Bob");
  auto page = store.List("", 2);
  ASSERT_EQ(page.size(), 2u);
  EXPECT_EQ(page[0].id, "alice");
  EXPECT_EQ(page[1].id, "bob");
  auto rest = store.List("bob", 2);
  ASSERT_EQ(rest.size(), 1u);
  EXPECT_EQ(rest[0].id, "carol");
  ASSERT_TRUE(store.Delete("bob").ok());
  EXPECT_EQ(store.Get("bob").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(store.Delete("bob").code(), absl::StatusCode::kNotFound);
}

}  // namespace
}  // namespace tether::identity
