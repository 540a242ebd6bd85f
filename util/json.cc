#include "util/json.h"

#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "util/logging.h"

namespace rgm {

std::string JsonString(const std::string& text) {
  std::string out = "\"";
  for (const char c : text) {
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\t': out += "\\t"; break;
      case '\r': out += "\\r"; break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          char buffer[8];
          std::snprintf(buffer, sizeof(buffer), "\\u%04x", static_cast<unsigned char>(c));
          out += buffer;
        } else {
          out += c;
        }
    }
  }
  return out + "\"";
}

JsonObject& JsonObject::Add(const std::string& key, double value) {
  if (!std::isfinite(value)) return AddJson(key, "null");
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.6g", value);
  return AddJson(key, buffer);
}

JsonObject& JsonObject::Add(const std::string& key, int64_t value) { return AddJson(key, std::to_string(value)); }

JsonObject& JsonObject::Add(const std::string& key, bool value) { return AddJson(key, value ? "true" : "false"); }

JsonObject& JsonObject::Add(const std::string& key, const std::string& value) {
  return AddJson(key, JsonString(value));
}

JsonObject& JsonObject::Add(const std::string& key, const JsonObject& value) { return AddJson(key, value.Inline()); }

JsonObject& JsonObject::AddJson(const std::string& key, const std::string& json) {
  entries_.emplace_back(JsonString(key), json);
  return *this;
}

JsonObject& JsonObject::Merge(const JsonObject& other) {
  entries_.insert(entries_.end(), other.entries_.begin(), other.entries_.end());
  return *this;
}

std::string JsonObject::Inline() const {
  std::string out = "{";
  for (size_t k = 0; k < entries_.size(); ++k) out += (k ? ", " : "") + entries_[k].first + ": " + entries_[k].second;
  return out + "}";
}

std::string JsonObject::Document() const {
  std::string out = "{";
  for (size_t k = 0; k < entries_.size(); ++k) {
    out += (k ? ",\n  " : "\n  ") + entries_[k].first + ": " + entries_[k].second;
  }
  return out + "\n}\n";
}

namespace {

class JsonParser {
 public:
  JsonParser(const std::string& text, const std::string& what) : text_(text), what_(what) {}

  JsonValue Document() {
    JsonValue v = Value();
    Space();
    if (pos_ != text_.size()) Fail("text after the value");
    return v;
  }

 private:
  [[noreturn]] void Fail(const char* problem) const {
    RGM_USER_ERROR << what_ << ": not valid JSON (" << problem << " at byte " << pos_ << ")";
  }
  void Space() {
    while (pos_ < text_.size() && std::isspace(static_cast<unsigned char>(text_[pos_]))) ++pos_;
  }
  bool Take(char c) {
    Space();
    if (pos_ < text_.size() && text_[pos_] == c) {
      ++pos_;
      return true;
    }
    return false;
  }
  void Expect(char c) {
    if (!Take(c)) Fail("unexpected character");
  }
  bool Word(const char* word) {
    const size_t n = std::char_traits<char>::length(word);
    if (text_.compare(pos_, n, word) != 0) return false;
    pos_ += n;
    return true;
  }
  std::string String() {
    Expect('"');
    std::string out;
    while (pos_ < text_.size() && text_[pos_] != '"') {
      char c = text_[pos_++];
      if (c == '\\') {
        if (pos_ >= text_.size()) Fail("unfinished escape");
        c = text_[pos_++];
        static const std::string kEscaped = "ntrbf", kMeant = "\n\t\r\b\f";
        const size_t simple = kEscaped.find(c);
        if (simple != std::string::npos) {
          out += kMeant[simple];
          continue;
        }
        switch (c) {
          case 'u': {
            if (pos_ + 4 > text_.size()) Fail("unfinished \\u escape");
            const long code = std::strtol(text_.substr(pos_, 4).c_str(), nullptr, 16);
            pos_ += 4;
            if (code < 0x80) {
              out += static_cast<char>(code);
            } else if (code < 0x800) {
              out += static_cast<char>(0xC0 | (code >> 6));
              out += static_cast<char>(0x80 | (code & 0x3F));
            } else {
              out += static_cast<char>(0xE0 | (code >> 12));
              out += static_cast<char>(0x80 | ((code >> 6) & 0x3F));
              out += static_cast<char>(0x80 | (code & 0x3F));
            }
            break;
          }
          default: out += c;  // " \\ /
        }
      } else {
        out += c;
      }
    }
    if (pos_ >= text_.size()) Fail("unfinished string");
    ++pos_;
    return out;
  }
  JsonValue Value() {
    Space();
    if (pos_ >= text_.size()) Fail("no value");
    JsonValue v;
    const char c = text_[pos_];
    if (c == '{') {
      v.kind = JsonValue::Kind::kObject;
      ++pos_;
      if (Take('}')) return v;
      do {
        Space();
        const std::string key = String();
        Expect(':');
        v.object[key] = Value();
      } while (Take(','));
      Expect('}');
    } else if (c == '[') {
      v.kind = JsonValue::Kind::kArray;
      ++pos_;
      if (Take(']')) return v;
      do v.array.push_back(Value());
      while (Take(','));
      Expect(']');
    } else if (c == '"') {
      v.kind = JsonValue::Kind::kString;
      v.string = String();
    } else if (Word("true")) {
      v.kind = JsonValue::Kind::kBool;
      v.boolean = true;
    } else if (Word("false")) {
      v.kind = JsonValue::Kind::kBool;
    } else if (Word("null")) {
      v.kind = JsonValue::Kind::kNull;
    } else {
      char* end = nullptr;
      v.number = std::strtod(text_.c_str() + pos_, &end);
      if (end == text_.c_str() + pos_) Fail("unexpected character");
      v.kind = JsonValue::Kind::kNumber;
      pos_ = static_cast<size_t>(end - text_.c_str());
    }
    return v;
  }

  const std::string& text_;
  std::string what_;
  size_t pos_ = 0;
};

}  // namespace

const JsonValue* JsonValue::Find(const std::string& key) const {
  const auto it = object.find(key);
  return it == object.end() ? nullptr : &it->second;
}

double JsonValue::Number(const std::string& key, double fallback) const {
  const JsonValue* v = Find(key);
  return v && v->kind == Kind::kNumber ? v->number : fallback;
}

std::string JsonValue::String(const std::string& key, const std::string& fallback) const {
  const JsonValue* v = Find(key);
  return v && v->kind == Kind::kString ? v->string : fallback;
}

JsonValue ParseJson(const std::string& text, const std::string& what) { return JsonParser(text, what).Document(); }

JsonValue ReadJsonFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) RGM_USER_ERROR << path << ": cannot read";
  std::stringstream buffer;
  buffer << in.rdbuf();
  return ParseJson(buffer.str(), path);
}

}  // namespace rgm
