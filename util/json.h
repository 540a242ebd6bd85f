// The one JSON writer of the reports (report.json, eval reports): an object
// of keys in the order added; numbers that are not finite become null.
// Nested objects are written on one line, the outer object a key per line.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

namespace rgm {

class JsonObject {
 public:
  JsonObject& Add(const std::string& key, double value);
  JsonObject& Add(const std::string& key, int value) { return Add(key, static_cast<int64_t>(value)); }
  JsonObject& Add(const std::string& key, int64_t value);
  JsonObject& Add(const std::string& key, size_t value) { return Add(key, static_cast<int64_t>(value)); }
  JsonObject& Add(const std::string& key, bool value);
  JsonObject& Add(const std::string& key, const std::string& value);
  JsonObject& Add(const std::string& key, const char* value) { return Add(key, std::string(value)); }
  JsonObject& Add(const std::string& key, const JsonObject& value);
  // Appends the other object's entries.
  JsonObject& Merge(const JsonObject& other);
  // A value that is JSON already (e.g. Profile::Json()).
  JsonObject& AddJson(const std::string& key, const std::string& json);

  // The object on one line.
  std::string Inline() const;
  // The object with a key per line and a final newline (the reports' files).
  std::string Document() const;

 private:
  std::vector<std::pair<std::string, std::string>> entries_;  // key (escaped and quoted), value text
};

// `text` as a JSON string literal, quotes included.
std::string JsonString(const std::string& text);

// A parsed JSON value, for reading the reports back (rgm report). Objects
// keep their keys sorted; a missing key or a value of another kind reads as
// the fallback.
struct JsonValue {
  enum class Kind { kNull, kBool, kNumber, kString, kArray, kObject };
  Kind kind = Kind::kNull;
  bool boolean = false;
  double number = 0;
  std::string string;
  std::vector<JsonValue> array;
  std::map<std::string, JsonValue> object;

  const JsonValue* Find(const std::string& key) const;
  double Number(const std::string& key, double fallback = 0) const;
  std::string String(const std::string& key, const std::string& fallback = "") const;
};

// The value of a JSON text; UserError "`what`: ..." on malformed input.
JsonValue ParseJson(const std::string& text, const std::string& what);
// The value of a JSON file; UserError naming it when unreadable or malformed.
JsonValue ReadJsonFile(const std::string& path);

}  // namespace rgm
