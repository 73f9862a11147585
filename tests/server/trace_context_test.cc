// W3C traceparent and request-id checks (proto/trace/trace_context.h), examples from the
// recommendation (https://www.w3.org/TR/trace-context/#examples-of-http-traceparent-headers).
#include "trace/trace_context.h"

#include <gtest/gtest.h>

#include <regex>
#include <set>

namespace deltavol::trace {
namespace {

TEST(TraceContext, TraceparentsAsTheRecommendationReadsThem) {
  EXPECT_TRUE(ValidTraceparent("00-4bf92f3577b34da6a3ce929d0e0e4736-00f067aa0ba902b7-01"));
  EXPECT_TRUE(ValidTraceparent("00-4bf92f3577b34da6a3ce929d0e0e4736-00f067aa0ba902b7-00"));
  // A later version may append fields after a dash; version 00 may not.
  EXPECT_TRUE(ValidTraceparent("cc-4bf92f3577b34da6a3ce929d0e0e4736-00f067aa0ba902b7-01-what"));
  EXPECT_FALSE(ValidTraceparent("00-4bf92f3577b34da6a3ce929d0e0e4736-00f067aa0ba902b7-01-x"));
  EXPECT_FALSE(ValidTraceparent("ff-4bf92f3577b34da6a3ce929d0e0e4736-00f067aa0ba902b7-01"));
  EXPECT_FALSE(ValidTraceparent("00-00000000000000000000000000000000-00f067aa0ba902b7-01"));
  EXPECT_FALSE(ValidTraceparent("00-4bf92f3577b34da6a3ce929d0e0e4736-0000000000000000-01"));
  EXPECT_FALSE(ValidTraceparent("00-4BF92F3577B34DA6A3CE929D0E0E4736-00f067aa0ba902b7-01"));
  EXPECT_FALSE(ValidTraceparent("00-4bf92f3577b34da6a3ce929d0e0e473-00f067aa0ba902b7-01"));
  EXPECT_FALSE(ValidTraceparent("00_4bf92f3577b34da6a3ce929d0e0e4736-00f067aa0ba902b7-01"));
  EXPECT_FALSE(ValidTraceparent(""));
  EXPECT_EQ(TraceId("00-4bf92f3577b34da6a3ce929d0e0e4736-00f067aa0ba902b7-01"),
            "4bf92f3577b34da6a3ce929d0e0e4736");
  EXPECT_EQ(TraceId("garbage"), "");
}

TEST(TraceContext, NewIdsAreValidAndDistinct) {
  std::set<std::string> traces, requests;
  for (int i = 0; i < 1000; ++i) {
    const std::string t = NewTraceparent(), r = NewRequestId();
    ASSERT_TRUE(ValidTraceparent(t)) << t;
    ASSERT_TRUE(std::regex_match(r, std::regex("[0-9a-f]{32}"))) << r;
    traces.insert(TraceId(t));
    requests.insert(r);
  }
  EXPECT_EQ(traces.size(), 1000u);
  EXPECT_EQ(requests.size(), 1000u);
}

TEST(TraceContext, RequestIds) {
  EXPECT_TRUE(ValidRequestId("mes-order-4711"));
  EXPECT_TRUE(ValidRequestId(std::string(128, 'a')));
  EXPECT_FALSE(ValidRequestId(std::string(129, 'a')));
  EXPECT_FALSE(ValidRequestId(""));
  EXPECT_FALSE(ValidRequestId("two words"));
  EXPECT_FALSE(ValidRequestId("line\nbreak"));
  EXPECT_FALSE(ValidRequestId("caf\xc3\xa9"));
}

}  // namespace
}  // namespace deltavol::trace
