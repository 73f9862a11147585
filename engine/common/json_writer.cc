#include "common/json_writer.h"

#include <charconv>
#include <cmath>

namespace deltavol {

void JsonWriter::NewLine() {
  if (indent_ <= 0) return;
  out_.push_back('\n');
  out_.append(counts_.size() * indent_, ' ');
}

void JsonWriter::BeforeValue() {
  if (after_key_) {
    after_key_ = false;
    return;
  }
  if (!counts_.empty()) {
    if (counts_.back()++ > 0) out_.push_back(',');
    NewLine();
  }
}

void JsonWriter::BeginObject() {
  BeforeValue();
  out_.push_back('{');
  counts_.push_back(0);
}

void JsonWriter::EndObject() {
  const bool had_items = counts_.back() > 0;
  counts_.pop_back();
  if (had_items) NewLine();
  out_.push_back('}');
}

void JsonWriter::BeginArray() {
  BeforeValue();
  out_.push_back('[');
  counts_.push_back(0);
}

void JsonWriter::EndArray() {
  const bool had_items = counts_.back() > 0;
  counts_.pop_back();
  if (had_items) NewLine();
  out_.push_back(']');
}

void JsonWriter::Key(std::string_view key) {
  String(key);
  out_.push_back(':');
  if (indent_ > 0) out_.push_back(' ');
  after_key_ = true;
}

void JsonWriter::String(std::string_view value) {
  BeforeValue();
  out_.push_back('"');
  for (unsigned char c : value) {
    switch (c) {
      case '"':
        out_ += "\\\"";
        break;
      case '\\':
        out_ += "\\\\";
        break;
      case '\n':
        out_ += "\\n";
        break;
      case '\r':
        out_ += "\\r";
        break;
      case '\t':
        out_ += "\\t";
        break;
      default:
        if (c < 0x20) {
          static const char* kHex = "0123456789abcdef";
          out_ += "\\u00";
          out_.push_back(kHex[c >> 4]);
          out_.push_back(kHex[c & 15]);
        } else {
          out_.push_back(static_cast<char>(c));
        }
    }
  }
  out_.push_back('"');
}

void JsonWriter::Double(double value) {
  if (!std::isfinite(value)) {
    Null();
    return;
  }
  BeforeValue();
  char buf[32];
  auto res = std::to_chars(buf, buf + sizeof(buf), value);
  out_.append(buf, res.ptr);
}

void JsonWriter::Int(int64_t value) {
  BeforeValue();
  out_ += std::to_string(value);
}

void JsonWriter::Uint(uint64_t value) {
  BeforeValue();
  out_ += std::to_string(value);
}

void JsonWriter::Bool(bool value) {
  BeforeValue();
  out_ += value ? "true" : "false";
}

void JsonWriter::Null() {
  BeforeValue();
  out_ += "null";
}

void JsonWriter::DoubleArray(std::string_view key, const double* values, size_t n) {
  Key(key);
  InlineDoubles(values, n);
}

void JsonWriter::MatrixRows(std::string_view key, const double* values, int rows, int cols) {
  Key(key);
  BeginArray();
  for (int i = 0; i < rows; ++i) InlineDoubles(values + static_cast<size_t>(i) * cols, cols);
  EndArray();
}

void JsonWriter::InlineDoubles(const double* values, size_t n) {
  BeginArray();
  const int saved = indent_;
  indent_ = 0;  // numeric arrays stay on one line
  for (size_t i = 0; i < n; ++i) Double(values[i]);
  indent_ = saved;
  counts_.back() = 0;  // closing bracket on the same line
  EndArray();
}

}  // namespace deltavol
