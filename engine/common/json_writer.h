// Minimal streaming JSON writer used for report.json, `inspect --json` and bench output.
//
//   JsonWriter w;
//   w.BeginObject(); w.Key("volume_mm3"); w.Double(1.5); w.EndObject();
//   std::string text = w.str();
//
// Doubles are written in shortest round-trip form; NaN and Inf are written as null (JSON has no
// representation for them). Strings are escaped per RFC 8259.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace deltavol {

class JsonWriter {
 public:
  // indent = 0 writes compact JSON; otherwise pretty-prints with that many spaces per level.
  explicit JsonWriter(int indent = 2) : indent_(indent) {}

  void BeginObject();
  void EndObject();
  void BeginArray();
  void EndArray();
  void Key(std::string_view key);
  void String(std::string_view value);
  void Double(double value);
  void Int(int64_t value);
  void Uint(uint64_t value);
  void Bool(bool value);
  void Null();

  // Convenience: Key(k) followed by the value.
  void Field(std::string_view key, std::string_view value) {
    Key(key);
    String(value);
  }
  void Field(std::string_view key, const char* value) {
    Key(key);
    String(value);
  }
  void Field(std::string_view key, double value) {
    Key(key);
    Double(value);
  }
  void Field(std::string_view key, int64_t value) {
    Key(key);
    Int(value);
  }
  void Field(std::string_view key, uint64_t value) {
    Key(key);
    Uint(value);
  }
  void Field(std::string_view key, int value) {
    Key(key);
    Int(value);
  }
  void Field(std::string_view key, bool value) {
    Key(key);
    Bool(value);
  }
  void DoubleArray(std::string_view key, const double* values, size_t n);
  // An array of numbers on one line, as a value (e.g. a matrix row).
  void InlineDoubles(const double* values, size_t n);
  // Key(key) and a rows x cols matrix as an array of rows; `values` in row-major order.
  void MatrixRows(std::string_view key, const double* values, int rows, int cols);

  const std::string& str() const { return out_; }

 private:
  void BeforeValue();
  void NewLine();

  int indent_;
  std::string out_;
  // One entry per open container: number of elements written so far.
  std::vector<int> counts_;
  bool after_key_ = false;
};

}  // namespace deltavol
