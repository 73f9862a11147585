// Internal: a line-aware tokenizer for the text formats (ASCII STL/PLY, OBJ, XYZ, PCD headers).
// Not part of the public engine API.
#pragma once

#include <charconv>
#include <cmath>
#include <cstdint>
#include <string>
#include <string_view>

namespace deltavol::io::internal {

// Parses a whole token as a double. Accepts a leading '+', rejects trailing garbage.
inline bool ParseDouble(std::string_view tok, double* out) {
  if (!tok.empty() && tok.front() == '+') tok.remove_prefix(1);
  if (tok.empty()) return false;
  auto res = std::from_chars(tok.data(), tok.data() + tok.size(), *out);
  return res.ec == std::errc() && res.ptr == tok.data() + tok.size();
}

inline bool ParseInt64(std::string_view tok, int64_t* out) {
  if (!tok.empty() && tok.front() == '+') tok.remove_prefix(1);
  if (tok.empty()) return false;
  auto res = std::from_chars(tok.data(), tok.data() + tok.size(), *out);
  return res.ec == std::errc() && res.ptr == tok.data() + tok.size();
}

inline bool ParseUint64(std::string_view tok, uint64_t* out) {
  if (tok.empty() || tok.front() == '-') return false;
  if (tok.front() == '+') tok.remove_prefix(1);
  auto res = std::from_chars(tok.data(), tok.data() + tok.size(), *out);
  return res.ec == std::errc() && res.ptr == tok.data() + tok.size();
}

inline bool IsSpace(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\f' || c == '\v'; }

// Splits a buffer into lines (handles \n and \r\n) and whitespace-separated tokens, tracking the
// 1-based line number of what it last returned, for error messages.
class TextScanner {
 public:
  explicit TextScanner(std::string_view data) : data_(data) {}

  // Next token, crossing line ends. Empty when the buffer is exhausted.
  std::string_view NextToken() {
    while (pos_ < data_.size() && (data_[pos_] == '\n' || IsSpace(data_[pos_]))) {
      if (data_[pos_] == '\n') ++cur_line_;
      ++pos_;
    }
    last_line_ = cur_line_;
    const size_t start = pos_;
    while (pos_ < data_.size() && data_[pos_] != '\n' && !IsSpace(data_[pos_])) ++pos_;
    return data_.substr(start, pos_ - start);
  }

  // Rest of the current line (or the next whole line) without its terminator; false at end.
  bool NextLine(std::string_view* line) {
    if (pos_ >= data_.size()) return false;
    last_line_ = cur_line_;
    const size_t start = pos_;
    const size_t nl = data_.find('\n', pos_);
    size_t end = nl == std::string_view::npos ? data_.size() : nl;
    pos_ = nl == std::string_view::npos ? data_.size() : nl + 1;
    if (nl != std::string_view::npos) ++cur_line_;
    if (end > start && data_[end - 1] == '\r') --end;
    *line = data_.substr(start, end - start);
    return true;
  }

  uint64_t line() const { return last_line_; }
  size_t offset() const { return pos_; }
  size_t remaining() const { return data_.size() - pos_; }
  bool at_end() const { return pos_ >= data_.size(); }

 private:
  std::string_view data_;
  size_t pos_ = 0;
  uint64_t cur_line_ = 1;
  uint64_t last_line_ = 1;
};

// Splits one line into fields separated by whitespace, ',' or ';'. Returns the number of fields
// stored (at most max_fields); *total receives the number present.
inline size_t SplitFields(std::string_view line, std::string_view* fields, size_t max_fields,
                          size_t* total) {
  size_t n = 0, count = 0, i = 0;
  while (i < line.size()) {
    while (i < line.size() && (IsSpace(line[i]) || line[i] == ',' || line[i] == ';')) ++i;
    if (i >= line.size()) break;
    const size_t start = i;
    while (i < line.size() && !IsSpace(line[i]) && line[i] != ',' && line[i] != ';') ++i;
    if (n < max_fields) fields[n++] = line.substr(start, i - start);
    ++count;
  }
  if (total) *total = count;
  return n;
}

}  // namespace deltavol::io::internal
