#include "sfm/pairing.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <set>
#include <opencv2/imgcodecs.hpp>

#include "tests/support/test_util.h"
#include "util/image_io.h"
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
  o.mode = PairingMode::kSequential;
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
  o.mode = PairingMode::kPairs;
  o.match_list_path = dir.File("pairs.txt");
  EXPECT_EQ(MakePairs(Names(5), o).size(), 2u);  // the duplicate is dropped
  {
    std::ofstream f(dir.File("bad.txt"));
    f << "img100.jpg nothere.jpg\n";
  }
  o.match_list_path = dir.File("bad.txt");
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

namespace rgm {
namespace {

// Local features of an image of one of two "places": unit vectors around
// that place's directions, with noise.
cv::Mat PlaceFeatures(int place, int image, int rows = 300, int dims = 16) {
  cv::RNG rng(1000 * place + image);
  cv::Mat f(rows, dims, CV_32F);
  for (int r = 0; r < rows; ++r) {
    const int word = (r * 7 + image) % 4;  // four "visual words" per place
    for (int d = 0; d < dims; ++d) {
      const float base = d == place * 8 + word ? 1.0f : (d == place * 8 + 4 + word ? 0.5f : 0.0f);
      f.at<float>(r, d) = base + static_cast<float>(rng.gaussian(0.05));
    }
  }
  return f;
}

TEST(Retrieval, PairsAreDeterministicWithoutSelfOrDuplicatePairs) {
  std::vector<cv::Mat> local;
  for (int i = 0; i < 9; ++i) local.push_back(PlaceFeatures(i % 2, i));
  RetrievalOptions o;
  o.num_neighbors = 3;
  o.sequential_neighbors = 1;
  o.vocabulary_size = 8;
  const cv::Mat d1 = GlobalDescriptors(local, o), d2 = GlobalDescriptors(local, o);
  ASSERT_EQ(d1.rows, 9);
  EXPECT_EQ(cv::norm(d1, d2, cv::NORM_INF), 0.0);
  const auto p1 = RetrievalPairs(d1, o), p2 = RetrievalPairs(d2, o);
  EXPECT_EQ(p1, p2);
  std::set<std::pair<int, int>> seen;
  for (auto [a, b] : p1) {
    EXPECT_LT(a, b);  // never an image with itself, one order only
    EXPECT_TRUE(seen.insert({a, b}).second) << "pair " << a << "-" << b << " twice";
  }
  EXPECT_LE(p1.size(), 9u * 4u);
  // Every image has its sequential successor.
  for (int i = 0; i + 1 < 9; ++i) EXPECT_TRUE(seen.count({i, i + 1})) << i;
}

TEST(Retrieval, NeighboursComeFromTheSamePlace) {
  std::vector<cv::Mat> local;
  for (int i = 0; i < 10; ++i) local.push_back(PlaceFeatures(i < 5 ? 0 : 1, i));
  RetrievalOptions o;
  o.num_neighbors = 3;
  o.vocabulary_size = 8;
  const auto pairs = RetrievalPairs(GlobalDescriptors(local, o), o);
  ASSERT_FALSE(pairs.empty());
  for (auto [a, b] : pairs) EXPECT_EQ(a < 5, b < 5) << "pair " << a << "-" << b << " joins the two places";
  // Through MakePairs, in name order for the sequential part.
  PairingOptions po;
  po.mode = PairingMode::kRetrieval;
  po.retrieval = o;
  const cv::Mat d = GlobalDescriptors(local, o);
  EXPECT_EQ(MakePairs(Names(10), po, &d), pairs);
  // auto (the default): retrieval once an image has more others than
  // num_neighbors; the same pairs as --match_type retrieval then.
  po.mode = PairingMode::kAuto;
  EXPECT_EQ(PairingOptions().mode, PairingMode::kAuto);
  EXPECT_EQ(ResolvedPairingMode(po, 10), PairingMode::kRetrieval);
  EXPECT_EQ(MakePairs(Names(10), po, &d), pairs);
}

// auto with few images: every pair, no descriptors needed; the other modes
// are what they say.
TEST(Pairing, AutoIsExhaustiveWhileRetrievalWouldPickEveryPair) {
  PairingOptions o;
  o.retrieval.num_neighbors = 4;
  EXPECT_EQ(ResolvedPairingMode(o, 5), PairingMode::kExhaustive);
  EXPECT_EQ(ResolvedPairingMode(o, 6), PairingMode::kRetrieval);
  EXPECT_EQ(ResolvedPairingMode(o, 6, /*retrieval_available=*/false), PairingMode::kExhaustive);
  EXPECT_EQ(MakePairs(Names(5), o).size(), 10u);
  EXPECT_ANY_THROW(MakePairs(Names(6), o));  // retrieval without descriptors: a programmer's error
  o.mode = PairingMode::kExhaustive;
  EXPECT_EQ(ResolvedPairingMode(o, 100), PairingMode::kExhaustive);
  o.retrieval.num_neighbors = 0;
  o.mode = PairingMode::kAuto;
  EXPECT_ANY_THROW(o.Check());  // auto checks the retrieval options it may use
}

}  // namespace
}  // namespace rgm

namespace rgm {
namespace {

// Image names are paths relative to the folder as listed: a symbolic link
// keeps its own name (two scenes linked into one folder under prefixes).
TEST(ListImages, SymbolicLinksKeepTheirNames) {
  testing::TempDir dir;
  std::filesystem::create_directories(dir.File("elsewhere"));
  std::filesystem::create_directories(dir.File("images/sub"));
  cv::imwrite(dir.File("elsewhere/0000.png"), cv::Mat(4, 4, CV_8UC1, cv::Scalar(9)));
  std::filesystem::create_symlink(dir.File("elsewhere/0000.png"), dir.File("images/a_0000.png"));
  cv::imwrite(dir.File("images/sub/b.png"), cv::Mat(4, 4, CV_8UC1, cv::Scalar(9)));
  const std::vector<std::string> expected = {"a_0000.png", "sub/b.png"};
  EXPECT_EQ(ListImages(dir.File("images")), expected);
  EXPECT_EQ(ListImages(dir.File("images") + "/"), expected);
}

}  // namespace
}  // namespace rgm
