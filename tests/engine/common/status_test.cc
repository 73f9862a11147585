// StatusOr (common/status.h): a value taken from an error aborts with the status, not undefined
// behaviour.
#include "common/status.h"

#include <gtest/gtest.h>

#include <string>

namespace deltavol {
namespace {

TEST(StatusOrDeathTest, ValueOfAnErrorAbortsWithTheStatus) {
  const StatusOr<std::string> missing = NotFoundError("no such blob");
  EXPECT_FALSE(missing.ok());
  EXPECT_DEATH((void)missing.value(), "StatusOr accessed without a value: NOT_FOUND: no such blob");
  EXPECT_DEATH((void)StatusOr<int>(InvalidArgumentError("bad")).value(), "INVALID_ARGUMENT: bad");
#ifndef NDEBUG
  EXPECT_DEATH((void)*missing, "NOT_FOUND");
#endif
}

TEST(StatusOr, AValueAndAnOkStatus) {
  StatusOr<std::string> v = std::string("mesh");
  ASSERT_TRUE(v.ok());
  EXPECT_EQ(v.value(), "mesh");
  EXPECT_EQ(v->size(), 4u);
  const StatusOr<int> wrong = OkStatus();  // a programming error, made an INTERNAL error
  EXPECT_EQ(wrong.status().code(), StatusCode::kInternal);
}

}  // namespace
}  // namespace deltavol
