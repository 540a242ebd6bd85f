// util/ directly: the LRU cache's budget and order, the JSON writer and
// reader, the option parser's forms and refusals, the heap's huge pages.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <map>
#include <string>
#include <vector>

#include "util/allocator.h"
#include "util/json.h"
#include "util/logging.h"
#include "util/lru_cache.h"
#include "util/options.h"

namespace rgm {
namespace {

// Each test runs in a process of its own (gtest_discover_tests), so the heap
// set-up here does not reach the others.
TEST(Heap, TheReservedRangeIsBackedByHugePagesOnceTouched) {
  const std::string mode = TransparentHugePagesMode();
  if (mode.empty() || mode == "never") GTEST_SKIP() << "transparent huge pages are off on this machine";
  const long long before = HugePageHeapBytes();
  ASSERT_GE(before, 0);
  KeepLargeFreedBlocks();
  EXPECT_NE(HeapSetup().find("MiB of heap advised for huge pages"), std::string::npos) << HeapSetup();
  // 64 MiB from the reserved range, touched: backed by 2-MiB pages, not 16384 small ones.
  constexpr size_t kBytes = size_t{64} << 20;
  char* block = static_cast<char*>(std::malloc(kBytes));
  ASSERT_NE(block, nullptr);
  std::memset(block, 1, kBytes);
  const long long after = HugePageHeapBytes();
  long long sum = 0;  // read back, so that the block is not optimised away
  for (size_t k = 0; k < kBytes; k += 4096) sum += block[k];
  std::free(block);
  EXPECT_EQ(sum, static_cast<long long>(kBytes / 4096));
  EXPECT_GE(after - before, static_cast<long long>(kBytes / 2)) << "huge-page bytes before " << before << ", after " << after;
}

TEST(LruCache, DropsTheLeastRecentlyUsedBeyondItsBudget) {
  LruCache<int, std::string> cache(10, [](const std::string& s) { return static_cast<int64_t>(s.size()); });
  int made = 0;
  const auto make = [&](const std::string& s) {
    return [&made, s] {
      ++made;
      return s;
    };
  };
  EXPECT_EQ(*cache.Get(1, make("aaaa")), "aaaa");
  EXPECT_EQ(*cache.Get(2, make("bbbb")), "bbbb");
  EXPECT_EQ(*cache.Get(1, make("never")), "aaaa");  // kept: not made again
  EXPECT_EQ(made, 2);
  EXPECT_EQ(cache.bytes(), 8);
  // 12 bytes > 10: the least recently used (2, since 1 was just read) goes.
  auto held = cache.Get(3, make("cccc"));
  EXPECT_EQ(cache.size(), 2u);
  EXPECT_EQ(cache.Find(2), nullptr);
  EXPECT_NE(cache.Find(1), nullptr);
  EXPECT_EQ(cache.hits(), 2);    // Get(1) again and Find(1)
  EXPECT_EQ(cache.misses(), 3);  // 1, 2, 3 made
  // A value dropped from the cache lives on while someone holds it.
  cache.Get(4, make("dddddddddd"));
  EXPECT_EQ(*held, "cccc");
}

TEST(LruCache, KeepsItsMinimumEntriesHoweverLarge) {
  LruCache<int, std::string> cache(1, [](const std::string& s) { return static_cast<int64_t>(s.size()); }, 2);
  cache.Put(1, "large one");
  cache.Put(2, "large two");
  EXPECT_EQ(cache.size(), 2u);  // a pair needs both images
  cache.Put(3, "large three");
  EXPECT_EQ(cache.size(), 2u);
  EXPECT_EQ(cache.Find(1), nullptr);
}

TEST(Json, WritesWhatItReadsBack) {
  JsonObject inner;
  inner.Add("n", 3).Add("ok", true);
  JsonObject o;
  o.Add("name", std::string("a \"quoted\"\nline\\")).Add("x", 2.5).Add("bad", std::numeric_limits<double>::quiet_NaN())
      .Add("big", int64_t{1} << 40).Add("inner", inner);
  const std::string text = o.Document();
  EXPECT_NE(text.find("\"bad\": null"), std::string::npos) << text;  // not finite: null
  const JsonValue v = ParseJson(text, "test");
  EXPECT_EQ(v.String("name"), "a \"quoted\"\nline\\");
  EXPECT_DOUBLE_EQ(v.Number("x"), 2.5);
  EXPECT_EQ(v.Find("bad")->kind, JsonValue::Kind::kNull);
  EXPECT_DOUBLE_EQ(v.Number("big"), std::ldexp(1.0, 40));
  ASSERT_NE(v.Find("inner"), nullptr);
  EXPECT_DOUBLE_EQ(v.Find("inner")->Number("n"), 3);
  EXPECT_TRUE(v.Find("inner")->Find("ok")->boolean);
  EXPECT_DOUBLE_EQ(v.Number("missing", -1), -1);  // the fallback
  EXPECT_EQ(ParseJson("[1, \"two\", [3]]", "list").array.size(), 3u);
}

TEST(Json, MalformedTextIsAUserErrorNamingIt) {
  for (const char* text : {"{\"a\": }", "{\"a\": 1", "[1, 2", "\"open", "{\"a\" 1}"}) {
    try {
      ParseJson(text, "report.json");
      ADD_FAILURE() << "accepted: " << text;
    } catch (const UserError& e) {
      EXPECT_NE(std::string(e.what()).find("report.json"), std::string::npos) << e.what();
    }
  }
}

// argv from words (argv[0], argv[1] the program and command, as rgm's are).
struct Args {
  explicit Args(std::vector<std::string> words) : words_(std::move(words)) {
    for (auto& w : words_) pointers_.push_back(w.data());
  }
  int argc() const { return static_cast<int>(pointers_.size()); }
  char** argv() { return pointers_.data(); }

 private:
  std::vector<std::string> words_;
  std::vector<char*> pointers_;
};

enum class Colour { kRed, kBlue };

TEST(OptionParser, ValuesFlagsChoicesAndPassThrough) {
  std::string path;
  int count = 1;
  double ratio = 0.5;
  bool on = false, off = true;
  Colour colour = Colour::kRed;
  std::map<std::string, std::string> mapper;
  OptionParser p("usage");
  p.AddRequired("path", &path, "a path");
  p.Add("count", &count, "a count");
  p.Add("ratio", &ratio, "a ratio");
  p.Add("on", &on, "a switch");
  p.Add("off", &off, "another");
  p.Add("colour", &colour, {{"red", Colour::kRed}, {"blue", Colour::kBlue}}, "a colour");
  p.PassThrough("Mapper.", &mapper);
  Args args({"rgm", "cmd", "--path", "/a b", "--count=7", "--ratio", "0.25", "--on", "--off", "0", "--colour", "blue",
             "--Mapper.min_model_size", "3", "--Mapper.x=y"});
  ASSERT_TRUE(p.Parse(args.argc(), args.argv()));
  EXPECT_EQ(path, "/a b");
  EXPECT_EQ(count, 7);
  EXPECT_DOUBLE_EQ(ratio, 0.25);
  EXPECT_TRUE(on);  // a bare switch is on
  EXPECT_FALSE(off);
  EXPECT_EQ(colour, Colour::kBlue);
  EXPECT_EQ(mapper, (std::map<std::string, std::string>{{"Mapper.min_model_size", "3"}, {"Mapper.x", "y"}}));
  const std::string help = p.Help();
  EXPECT_NE(help.find("--count"), std::string::npos);
  EXPECT_NE(help.find("--Mapper.*"), std::string::npos);
}

TEST(OptionParser, RefusesWhatItCannotTakeNamingTheFlag) {
  const auto refused = [](std::vector<std::string> words, const std::string& expected) {
    int count = 1;
    Colour colour = Colour::kRed;
    std::string path;
    OptionParser p("usage");
    p.AddRequired("path", &path, "a path");
    p.Add("count", &count, "a count");
    p.Add("colour", &colour, {{"red", Colour::kRed}, {"blue", Colour::kBlue}}, "a colour");
    words.insert(words.begin(), {"rgm", "cmd"});
    Args args(words);
    try {
      p.Parse(args.argc(), args.argv());
      ADD_FAILURE() << "accepted: " << expected;
    } catch (const UserError& e) {
      EXPECT_NE(std::string(e.what()).find(expected), std::string::npos) << e.what();
    }
  };
  refused({"--path", "p", "--count", "seven"}, "--count");
  refused({"--path", "p", "--colour", "green"}, "--colour");
  refused({"--path", "p", "--cuont", "7"}, "unknown option --cuont");
  refused({"--count", "7"}, "missing required option --path");
  refused({"--path"}, "--path needs a value");
  refused({"--path", "p", "stray"}, "unexpected argument 'stray'");
  // --help asks for help: Parse says so instead of running.
  std::string path;
  OptionParser p("usage");
  p.AddRequired("path", &path, "a path");
  Args help({"rgm", "cmd", "--help"});
  testing::internal::CaptureStdout();
  EXPECT_FALSE(p.Parse(help.argc(), help.argv()));
  EXPECT_NE(testing::internal::GetCapturedStdout().find("usage"), std::string::npos);
  EXPECT_EQ(ParseIntList("4,2,1", "Matcher.iterations"), (std::vector<int>{4, 2, 1}));
  EXPECT_THROW(ParseIntList("4,x", "Matcher.iterations"), UserError);
}

}  // namespace
}  // namespace rgm
