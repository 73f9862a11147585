#include "io/png.h"

#include <png.h>

namespace deltavol::io {
namespace {

void Append(png_structp png, png_bytep data, png_size_t n) {
  static_cast<std::string*>(png_get_io_ptr(png))->append(reinterpret_cast<const char*>(data), n);
}

}  // namespace

StatusOr<std::string> EncodePng(const RgbImage& im) {
  if (im.width <= 0 || im.height <= 0 || im.width > 16384 || im.height > 16384 ||
      im.rgb.size() != 3ull * im.width * im.height) {
    return InvalidArgumentError("PNG: an empty image or a pixel buffer of the wrong size");
  }
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  if (!png) return InternalError("PNG: libpng could not start");
  png_infop info = png_create_info_struct(png);
  std::string out;
  // libpng reports errors by longjmp; nothing here needs unwinding past this frame.
  if (!info || setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, info ? &info : nullptr);
    return InternalError("PNG: libpng failed to encode the image");
  }
  png_set_write_fn(png, &out, Append, nullptr);
  png_set_IHDR(png, info, im.width, im.height, 8, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
               PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  for (int y = 0; y < im.height; ++y) {
    png_write_row(png, const_cast<png_bytep>(im.rgb.data() + 3ull * y * im.width));
  }
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return out;
}

}  // namespace deltavol::io
