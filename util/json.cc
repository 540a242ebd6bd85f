#include "util/json.h"

#include <cmath>
#include <cstdio>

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

}  // namespace rgm
