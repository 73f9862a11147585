// The queue page's HTML (server/web/queue_html.h): every value a client sent is escaped, and the
// rows say what the jobs are.
#include "web/queue_html.h"

#include <google/protobuf/util/time_util.h>
#include <gtest/gtest.h>

#include "pipeline/report_html.h"

namespace deltavol::server {
namespace {

using google::protobuf::util::TimeUtil;

v1::Job Hostile() {
  v1::Job job;
  job.set_id("j-0123456789abcdef");
  job.set_state(v1::FAILED);
  (*job.mutable_request()->mutable_labels())["part"] = "<script>alert(1)</script>";
  job.mutable_request()->set_mesh_name("a\"b'.stl");
  job.mutable_request()->set_scan_name("<img src=x onerror=alert(2)>.ply");
  job.mutable_error()->set_message("bad <b>input</b> & more");
  *job.mutable_create_time() = TimeUtil::MillisecondsToTimestamp(1'766'400'000'000);
  job.mutable_result()->add_warnings("<iframe>");
  job.set_submitted_by("<svg/onload=alert(3)>");  // a client certificate's common name
  return job;
}

TEST(QueueHtml, ClientValuesAreEscaped) {
  QueueView v;
  v.jobs = {Hostile()};
  v.now_unix_ms = 1'766'400'060'000;
  for (const std::string& page :
       {RenderQueue(v), RenderJob(v.jobs[0], v.now_unix_ms), RenderError(404, "no page /<x>")}) {
    EXPECT_EQ(page.find("<script"), std::string::npos) << page;
    EXPECT_EQ(page.find("<img"), std::string::npos) << page;
    EXPECT_EQ(page.find("<b>input"), std::string::npos) << page;
    EXPECT_EQ(page.find("<iframe"), std::string::npos) << page;
    EXPECT_EQ(page.find("<svg"), std::string::npos) << page;
    EXPECT_EQ(page.find("a\"b"), std::string::npos) << page;
  }
  const std::string q = RenderQueue(v);
  EXPECT_NE(q.find("&lt;script&gt;alert(1)&lt;/script&gt;"), std::string::npos);
  EXPECT_NE(q.find("a&quot;b&#39;.stl"), std::string::npos);
  EXPECT_NE(q.find("bad &lt;b&gt;input&lt;/b&gt; &amp; more"), std::string::npos);
  EXPECT_EQ(pipeline::HtmlEscape("<&>\"'"), "&lt;&amp;&gt;&quot;&#39;");
  EXPECT_NE(RenderJob(v.jobs[0], v.now_unix_ms).find("<th>submitted by</th><td>&lt;svg"),
            std::string::npos);
}

TEST(QueueHtml, RowsShowStateProgressAndDurations) {
  v1::Job running;
  running.set_id("j-00000000000000aa");
  running.set_state(v1::RUNNING);
  running.set_stage("registration");
  running.set_progress(0.25);
  *running.mutable_create_time() = TimeUtil::MillisecondsToTimestamp(1'000'000);
  *running.mutable_start_time() = TimeUtil::MillisecondsToTimestamp(4'000'000);
  QueueView v;
  v.jobs = {running};
  v.now_unix_ms = 4'090'000;  // 90 s after its start, 3000 s after it was created
  v.state_filter = "RUNNING";
  const std::string page = RenderQueue(v);
  EXPECT_NE(page.find("class=\"state RUNNING\">RUNNING<"), std::string::npos) << page;
  EXPECT_NE(page.find("registration <span class=\"bar\"><span style=\"width:25%\">"),
            std::string::npos);
  EXPECT_NE(page.find("50 min 00 s"), std::string::npos) << page;  // waited
  EXPECT_NE(page.find("1 min 30 s"), std::string::npos) << page;   // ran so far
  EXPECT_NE(page.find("<b>RUNNING</b>"), std::string::npos);       // the filter in use
  EXPECT_NE(page.find("http-equiv=\"refresh\" content=\"5\""), std::string::npos);
  v.jobs.clear();
  EXPECT_NE(RenderQueue(v).find("No jobs."), std::string::npos);
}

}  // namespace
}  // namespace deltavol::server
