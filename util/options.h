// Command-line options in COLMAP's style: `--name value` or `--name=value`,
// with sections written `--Section.field`. Every option has a default and a
// one-line help text; `--help` prints them all.
#pragma once

#include <functional>
#include <map>
#include <sstream>
#include <string>
#include <vector>

namespace rgm {

class OptionParser {
 public:
  explicit OptionParser(std::string usage) : usage_(std::move(usage)) {}

  void Add(const std::string& name, std::string* value, const std::string& help);
  void Add(const std::string& name, int* value, const std::string& help);
  void Add(const std::string& name, double* value, const std::string& help);
  void Add(const std::string& name, bool* value, const std::string& help);
  // A closed choice: the value is one of the table's names (see ChoiceTable).
  template <typename E>
  void Add(const std::string& name, E* value, const std::vector<std::pair<std::string, E>>& table,
           const std::string& help);
  // A required option: Parse fails with a clear message when it is absent.
  void Require(const std::string& name);
  // Add and Require in one.
  template <typename T>
  void AddRequired(const std::string& name, T* value, const std::string& help) {
    Add(name, value, help);
    Require(name);
  }
  // Options whose name starts with `prefix` (e.g. "Mapper.") and that are not
  // registered are collected into `sink` instead of being refused.
  void PassThrough(const std::string& prefix, std::map<std::string, std::string>* sink);

  // Parses argv[first..argc). Returns false when --help was asked (help is
  // printed). Throws UserError on unknown options or bad values.
  bool Parse(int argc, char** argv, int first = 2);
  std::string Help() const;

 private:
  struct Entry {
    std::string name;
    std::string help;
    std::string default_text;
    bool is_bool = false;
    std::function<void(const std::string&)> set;
  };
  void AddEntry(Entry entry);

  std::string usage_;
  std::vector<Entry> entries_;
  std::vector<std::string> required_;
  std::vector<std::pair<std::string, std::map<std::string, std::string>*>> pass_through_;
};

// A closed choice's names and values, e.g. {{"joint", Positioning::kJoint}, ...}.
template <typename E>
using ChoiceTable = std::vector<std::pair<std::string, E>>;

[[noreturn]] void ThrowBadOption(const char* flag, const std::string& value, const char* requirement);
inline std::string ToText(const std::string& v) { return v; }
inline std::string ToText(const char* v) { return v; }
template <typename T>
std::string ToText(const T& v) {
  std::ostringstream out;
  out << v;
  return out.str();
}

[[noreturn]] void ThrowUnknownChoice(const std::string& option_name, const std::string& text,
                                     const std::vector<std::string>& names);

// The value named `text`; a UserError naming --option_name and the names otherwise.
template <typename E>
E ParseChoice(const ChoiceTable<E>& table, const std::string& text, const std::string& option_name) {
  std::vector<std::string> names;
  for (const auto& [name, value] : table) {
    if (name == text) return value;
    names.push_back(name);
  }
  ThrowUnknownChoice(option_name, text, names);
}

// The name of `value` in `table` ("?" when absent).
template <typename E>
std::string ChoiceName(const ChoiceTable<E>& table, E value) {
  for (const auto& [name, v] : table) {
    if (v == value) return name;
  }
  return "?";
}

template <typename E>
void OptionParser::Add(const std::string& name, E* value, const ChoiceTable<E>& table, const std::string& help) {
  std::string names;
  for (const auto& entry : table) names += (names.empty() ? "" : " | ") + entry.first;
  AddEntry({name, help + " (" + names + ")", ChoiceName(table, *value), false,
            [name, value, table](const std::string& v) { *value = ParseChoice(table, v, name); }});
}

// The check of one option's value: a UserError "--FLAG VALUE: REQUIREMENT"
// when `ok` is false (COLMAP's CHECK_OPTION_* idea).
template <typename T>
void CheckOption(bool ok, const char* flag, const T& value, const char* requirement) {
  if (!ok) ThrowBadOption(flag, ToText(value), requirement);
}

// Parses comma-separated integers, e.g. "12,12,2".
std::vector<int> ParseIntList(const std::string& text, const std::string& option_name);

}  // namespace rgm
