#include "util/options.h"

#include <iostream>
#include <set>
#include <sstream>
#include <type_traits>

#include "util/logging.h"

namespace rgm {
namespace {

// An int or a double that is the whole of `text`, else a UserError naming --name.
template <typename T>
T ParseNumber(const std::string& name, const std::string& text) {
  try {
    size_t used = 0;
    T value;
    if constexpr (std::is_same_v<T, int>) value = std::stoi(text, &used);
    else value = std::stod(text, &used);
    if (used == text.size()) return value;
  } catch (const std::exception&) {
  }
  RGM_USER_ERROR << "--" << name << ": expected " << (std::is_same_v<T, int> ? "an integer" : "a number") << ", got '"
                 << text << "'";
}

int ParseInt(const std::string& name, const std::string& text) { return ParseNumber<int>(name, text); }
double ParseDouble(const std::string& name, const std::string& text) { return ParseNumber<double>(name, text); }

bool ParseBool(const std::string& name, const std::string& text) {
  if (text == "1" || text == "true" || text == "on" || text == "yes") return true;
  if (text == "0" || text == "false" || text == "off" || text == "no") return false;
  RGM_USER_ERROR << "--" << name << ": expected 0/1 or true/false, got '" << text << "'";
}

}  // namespace

void OptionParser::AddEntry(Entry entry) { entries_.push_back(std::move(entry)); }

void ThrowBadOption(const char* flag, const std::string& value, const char* requirement) {
  RGM_USER_ERROR << "--" << flag << " " << value << ": " << requirement;
}

void ThrowUnknownChoice(const std::string& option_name, const std::string& text, const std::vector<std::string>& names) {
  std::string list;
  for (size_t k = 0; k < names.size(); ++k) list += (k == 0 ? "" : ", ") + names[k];
  RGM_USER_ERROR << "--" << option_name << " must be one of " << list << ", got '" << text << "'";
}

void OptionParser::Add(const std::string& name, std::string* value, const std::string& help) {
  AddEntry({name, help, *value, false, [value](const std::string& v) { *value = v; }});
}

void OptionParser::Add(const std::string& name, int* value, const std::string& help) {
  AddEntry({name, help, std::to_string(*value), false,
            [name, value](const std::string& v) { *value = ParseInt(name, v); }});
}

void OptionParser::Add(const std::string& name, double* value, const std::string& help) {
  std::ostringstream def;
  def << *value;
  AddEntry({name, help, def.str(), false,
            [name, value](const std::string& v) { *value = ParseDouble(name, v); }});
}

void OptionParser::Add(const std::string& name, bool* value, const std::string& help) {
  AddEntry({name, help, *value ? "1" : "0", true,
            [name, value](const std::string& v) { *value = ParseBool(name, v); }});
}

void OptionParser::Require(const std::string& name) { required_.push_back(name); }

void OptionParser::PassThrough(const std::string& prefix, std::map<std::string, std::string>* sink) {
  pass_through_.emplace_back(prefix, sink);
}

std::string OptionParser::Help() const {
  std::ostringstream out;
  out << usage_ << "\n\nOptions:\n";
  for (const Entry& e : entries_) {
    const bool req = std::find(required_.begin(), required_.end(), e.name) != required_.end();
    out << "  --" << e.name;
    if (req) {
      out << " (required)";
    } else if (!e.default_text.empty()) {
      out << " (default: " << e.default_text << ")";
    }
    out << "\n      " << e.help << "\n";
  }
  for (const auto& p : pass_through_) {
    out << "  --" << p.first << "*\n      passed through to colmap\n";
  }
  return out.str();
}

bool OptionParser::Parse(int argc, char** argv, int first) {
  std::set<std::string> seen;
  for (int i = first; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg == "-h" || arg == "--help") {
      std::cout << Help();
      return false;
    }
    if (arg.rfind("--", 0) != 0) RGM_USER_ERROR << "unexpected argument '" << arg << "' (options start with --)";
    arg = arg.substr(2);
    std::string value;
    bool has_value = false;
    const size_t eq = arg.find('=');
    if (eq != std::string::npos) {
      value = arg.substr(eq + 1);
      arg = arg.substr(0, eq);
      has_value = true;
    }
    auto it = std::find_if(entries_.begin(), entries_.end(),
                           [&](const Entry& e) { return e.name == arg; });
    if (it == entries_.end()) {
      bool passed = false;
      for (auto& p : pass_through_) {
        if (arg.rfind(p.first, 0) == 0) {
          if (!has_value) {
            if (i + 1 >= argc) RGM_USER_ERROR << "--" << arg << " needs a value";
            value = argv[++i];
          }
          (*p.second)[arg] = value;
          passed = true;
          break;
        }
      }
      if (!passed) RGM_USER_ERROR << "unknown option --" << arg << " (see --help)";
      continue;
    }
    if (!has_value) {
      const bool next_is_value = i + 1 < argc && std::string(argv[i + 1]).rfind("--", 0) != 0;
      if (it->is_bool && !next_is_value) {
        value = "1";
      } else {
        if (i + 1 >= argc) RGM_USER_ERROR << "--" << arg << " needs a value";
        value = argv[++i];
      }
    }
    it->set(value);
    seen.insert(arg);
  }
  for (const std::string& name : required_) {
    if (!seen.count(name)) RGM_USER_ERROR << "missing required option --" << name << " (see --help)";
  }
  return true;
}

std::vector<int> ParseIntList(const std::string& text, const std::string& option_name) {
  std::vector<int> values;
  std::stringstream stream(text);
  std::string item;
  while (std::getline(stream, item, ',')) values.push_back(ParseInt(option_name, item));
  if (values.empty()) RGM_USER_ERROR << "--" << option_name << ": expected a comma-separated list";
  return values;
}

}  // namespace rgm
