// PNG output through libpng (Debian libpng-dev): the pictures of report.html.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "common/status.h"

namespace deltavol::io {

// An 8-bit RGB image, rows top to bottom: rgb.size() == 3 * width * height.
struct RgbImage {
  int width = 0, height = 0;
  std::vector<uint8_t> rgb;
};

// The PNG file's bytes. INVALID_ARGUMENT for an empty image or a buffer of the wrong size;
// INTERNAL when libpng fails.
StatusOr<std::string> EncodePng(const RgbImage& image);

}  // namespace deltavol::io
