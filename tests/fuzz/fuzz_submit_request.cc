// libFuzzer target: a SubmitRequest as the daemon receives it (protobuf wire bytes), through
// the checks Submit runs before it queues a job (server/service/submit_validation.h). It must
// be refused with a status or yield settings that pass pipeline::ValidateSettings.
#include <cstddef>
#include <cstdint>
#include <cstdlib>

#include "deltavol/v1/jobs.pb.h"
#include "pipeline/pipeline.h"
#include "service/submit_validation.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace deltavol;
  v1::SubmitRequest req;
  if (!req.ParseFromArray(data, static_cast<int>(size))) return 0;
  const auto settings = server::ValidateSubmit(req, 1ull << 32);
  if (!settings.ok()) return 0;
  if (!pipeline::ValidateSettings(*settings).ok())
    std::abort();  // accepted what the engine refuses
  return 0;
}
