// Wall-clock timings of the pipeline's stages and sub-stages (PipelineResult::timings_s and
// substage_timings_s, seconds).
#pragma once

#include <chrono>
#include <string>

#include "pipeline/pipeline.h"

namespace deltavol::pipeline {

// Adds `seconds` to the sub-stage `name` (PipelineResult::substage_timings_s; first use appends).
inline void AddSubstage(PipelineResult* r, const std::string& name, double seconds) {
  for (auto& [n, t] : r->substage_timings_s) {
    if (n == name) {
      t += seconds;
      return;
    }
  }
  r->substage_timings_s.emplace_back(name, seconds);
}

// Appends each stage's seconds since the previous Done (or construction) to r->timings_s.
class StageTimer {
 public:
  explicit StageTimer(PipelineResult* r) : r_(r), t0_(Clock::now()) {}
  void Done(const char* stage) {
    const auto now = Clock::now();
    r_->timings_s.emplace_back(stage, std::chrono::duration<double>(now - t0_).count());
    t0_ = now;
  }

 private:
  using Clock = std::chrono::steady_clock;
  PipelineResult* r_;
  Clock::time_point t0_;
};

// The seconds from construction to destruction, added to a sub-stage.
class SubstageTimer {
 public:
  SubstageTimer(PipelineResult* r, const char* name) : r_(r), name_(name), t0_(Clock::now()) {}
  ~SubstageTimer() {
    AddSubstage(r_, name_, std::chrono::duration<double>(Clock::now() - t0_).count());
  }
  SubstageTimer(const SubstageTimer&) = delete;
  SubstageTimer& operator=(const SubstageTimer&) = delete;

 private:
  using Clock = std::chrono::steady_clock;
  PipelineResult* r_;
  const char* name_;
  Clock::time_point t0_;
};

}  // namespace deltavol::pipeline
