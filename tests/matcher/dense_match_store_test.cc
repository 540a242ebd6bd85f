#include "matcher/dense_match_store.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "matcher/dense_match_store.h"
#include "matcher/flow_io.h"
#include "matcher/sampling.h"
#include "network/weights.h"
#include "pipeline/match_cache.h"
#include "pipeline/stages.h"
#include "tests/support/test_util.h"
#include "util/logging.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

class ProbeMatcher : public DenseMatcherInterface {
 public:
  DenseMatch Match(const ImageView& a, const ImageView&) override {
    ++matches;
    DenseMatch m;
    m.flow_ab = cv::Mat(a.pixels.size(), CV_32FC2, cv::Scalar(1.5, -2));
    m.certainty_ab = cv::Mat(a.pixels.size(), CV_32F, cv::Scalar(0.75));
    m.flow_ba = cv::Mat(a.pixels.size(), CV_32FC2, cv::Scalar(-1.5, 2));
    m.certainty_ba = cv::Mat(a.pixels.size(), CV_32F, cv::Scalar(0.25));
    m.scale_a = 0.5;
    m.scale_b = 0.25;
    return m;
  }
  std::string Describe() const override { return "probe (for people)"; }
  std::string Fingerprint() const override { return "probe " + precision; }
  void SetFullResolution(bool f) override { full = f; }
  cv::Mat LocalFeatures(const ImageView& image) override { return cv::Mat(3, 2, CV_32F, cv::Scalar(image.pixels.rows)); }
  bool HasLocalFeatures() const override { return true; }
  double CertaintyThreshold() const override { return 0.123; }
  int WorkingMaxSide() const override { return 321; }
  bool MatchesAnyImage() const override { return false; }
  std::string PrecisionName() const override { return precision; }
  bool AdoptPrecision(const std::string& p) override {
    precision = p;
    return true;
  }
  int matches = 0;
  bool full = true;
  std::string precision = "float32";
};

TEST(DenseMatchStore, PassesEveryCallThroughAndNamesItsFilesStably) {
  testing::TempDir dir;
  ProbeMatcher probe;
  StoredDenseMatcher stored(&probe, dir.File("store"));
  EXPECT_EQ(stored.Describe(), probe.Describe());
  EXPECT_EQ(stored.Fingerprint(), probe.Fingerprint());
  stored.SetFullResolution(false);
  EXPECT_FALSE(probe.full);
  const ImageView a{"a.png", cv::Mat(6, 8, CV_8UC3, cv::Scalar(1, 2, 3))}, b{"b.png", a.pixels};
  EXPECT_EQ(stored.LocalFeatures(a).rows, 3);
  EXPECT_EQ(stored.LocalFeatures(a).at<float>(0, 0), 6.0f);
  EXPECT_EQ(stored.CertaintyThreshold(), 0.123);
  EXPECT_EQ(stored.WorkingMaxSide(), 321);
  EXPECT_FALSE(stored.MatchesAnyImage());
  EXPECT_EQ(stored.PrecisionName(), "float32");
  EXPECT_TRUE(stored.AdoptPrecision("bfloat16"));
  EXPECT_EQ(probe.PrecisionName(), "bfloat16");
  // Stored once, then read back as it was.
  const DenseMatch first = stored.Match(a, b), second = stored.Match(a, b);
  EXPECT_EQ(probe.matches, 1);
  EXPECT_EQ(stored.hits(), 1);
  EXPECT_EQ(cv::norm(first.flow_ab, second.flow_ab, cv::NORM_INF), 0.0);
  EXPECT_EQ(second.certainty_ba.at<float>(2, 3), 0.25f);
  EXPECT_EQ(second.scale_b, 0.25);
  // The file name: FNV-1a of the names and the fingerprint, the same in every
  // build (the value worked out apart from this code).
  EXPECT_EQ(fs::path(stored.PathOf("a.png", "b.png")).filename().string(), "20cb5eb5f6e29952.dense");
  EXPECT_TRUE(fs::exists(stored.PathOf("a.png", "b.png")));
  // Another fingerprint (here: precision) is another file.
  stored.AdoptPrecision("float32");
  EXPECT_NE(stored.PathOf("a.png", "b.png"), dir.File("store") + "/20cb5eb5f6e29952.dense");
}

// rgm eval flow --output_path: the flow it measured, as a .flo file, and the
// picture of both images, ground truth, prediction and error.

}  // namespace
}  // namespace rgm
