#include "sfm/pairing.h"

#include <gtest/gtest.h>

#include <fstream>
#include <set>

#include "tests/support/test_util.h"
#include "util/logging.h"

namespace rgm {
namespace {

std::vector<std::string> Names(int n) {
  std::vector<std::string> names;
  for (int i = 0; i < n; ++i) names.push_back("img" + std::to_string(100 + i) + ".jpg");
  return names;
}

TEST(Pairing, ExhaustiveHasEveryPairOnce) {
  const auto pairs = MakePairs(Names(6), {});
  EXPECT_EQ(pairs.size(), 15u);
  std::set<std::pair<int, int>> unique(pairs.begin(), pairs.end());
  EXPECT_EQ(unique.size(), 15u);
}

TEST(Pairing, SequentialWithQuadraticOverlap) {
  PairingOptions o;
  o.mode = "sequential";
  o.overlap = 2;
  o.quadratic_overlap = false;
  EXPECT_EQ(MakePairs(Names(5), o).size(), 4u + 3u);
  o.quadratic_overlap = true;  // adds i -> i + 2^k for k < overlap: i+1 and i+2, already there
  EXPECT_EQ(MakePairs(Names(5), o).size(), 7u);
  o.overlap = 3;  // i+1, i+2, i+3 and quadratic i+4
  const auto pairs = MakePairs(Names(10), o);
  std::set<std::pair<int, int>> s(pairs.begin(), pairs.end());
  EXPECT_TRUE(s.count({0, 4}));
  EXPECT_FALSE(s.count({0, 5}));
  EXPECT_TRUE(s.count({0, 3}));
}

TEST(Pairing, FromFileAndUnknownNames) {
  testing::TempDir dir;
  {
    std::ofstream f(dir.File("pairs.txt"));
    f << "img100.jpg img101.jpg\n# comment\n\nimg101.jpg img100.jpg\nimg102.jpg img104.jpg\n";
  }
  PairingOptions o;
  o.mode = "file";
  o.pairs_path = dir.File("pairs.txt");
  EXPECT_EQ(MakePairs(Names(5), o).size(), 2u);  // the duplicate is dropped
  {
    std::ofstream f(dir.File("bad.txt"));
    f << "img100.jpg nothere.jpg\n";
  }
  o.pairs_path = dir.File("bad.txt");
  try {
    MakePairs(Names(5), o);
    FAIL() << "unknown image accepted";
  } catch (const UserError& e) {
    EXPECT_NE(std::string(e.what()).find("nothere.jpg"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("bad.txt:1"), std::string::npos);
  }
}

}  // namespace
}  // namespace rgm
