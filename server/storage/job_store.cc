#include "storage/job_store.h"

#include <google/protobuf/util/time_util.h>

namespace deltavol::server {

using google::protobuf::util::TimeUtil;

void MarkClaimed(v1::Job* job) {
  job->set_state(v1::RUNNING);
  job->set_attempt(job->attempt() + 1);
  *job->mutable_start_time() = TimeUtil::GetCurrentTime();
  job->set_stage("starting");
  job->set_progress(0);
}

void MarkRescued(v1::Job* job, int max_attempts) {
  job->set_stage("");
  job->set_progress(0);
  if (job->attempt() >= max_attempts) {
    job->set_state(v1::FAILED);
    *job->mutable_finish_time() = TimeUtil::GetCurrentTime();
    job->mutable_error()->set_code(static_cast<int>(StatusCode::kInternal));
    job->mutable_error()->set_message("the daemon stopped " + std::to_string(job->attempt()) +
                                      " times while running this job; giving up (max attempts " +
                                      std::to_string(max_attempts) + ")");
  } else {
    job->set_state(v1::QUEUED);
  }
}

}  // namespace deltavol::server
