// The match cache directly: pairs read back as written (either order of the
// names), rows of other settings ignored, an image's rows dropped when its
// file changes, state written once against other processes.
#include "pipeline/match_cache.h"

#include <gtest/gtest.h>

#include "tests/support/test_util.h"

namespace rgm {
namespace {

std::vector<Correspondence> Matches() { return {{1, 2, 3, 4, 0.9f}, {5.5f, 6.25f, 7, 8, 0.5f}}; }

bool Same(const std::vector<Correspondence>& a, const std::vector<Correspondence>& b) {
  if (a.size() != b.size()) return false;
  for (size_t k = 0; k < a.size(); ++k) {
    if (a[k].x1 != b[k].x1 || a[k].y1 != b[k].y1 || a[k].x2 != b[k].x2 || a[k].y2 != b[k].y2 ||
        a[k].score != b[k].score) {
      return false;
    }
  }
  return true;
}

TEST(MatchCache, PairsComeBackUnderTheirSettingsOnly) {
  testing::TempDir dir;
  const std::string path = dir.File("db.rgm-cache");
  {
    MatchCache cache(path, {"settings A", ""});
    EXPECT_FALSE(cache.Read("a.jpg", "b.jpg").has_value());
    cache.Write("a.jpg", "b.jpg", Matches());
    cache.Write("a.jpg", "c.jpg", {});
  }
  MatchCache again(path, {"settings A", ""});
  ASSERT_TRUE(again.Read("a.jpg", "b.jpg").has_value());
  EXPECT_TRUE(Same(*again.Read("a.jpg", "b.jpg"), Matches()));
  ASSERT_TRUE(again.Read("a.jpg", "c.jpg").has_value());  // an empty pair is a result too
  EXPECT_TRUE(again.Read("a.jpg", "c.jpg")->empty());
  MatchCache other(path, {"settings B", ""});
  EXPECT_FALSE(other.Read("a.jpg", "b.jpg").has_value());  // made under other settings
}

TEST(MatchCache, AChangedImageForgetsItsPairs) {
  testing::TempDir dir;
  MatchCache cache(dir.File("c"), {"s", ""});
  EXPECT_EQ(cache.UpdateImageRecord("a.jpg", {"fp1", 640, 480}), 0);
  EXPECT_EQ(cache.UpdateImageRecord("b.jpg", {"fpb", 640, 480}), 0);
  cache.Write("a.jpg", "b.jpg", Matches());
  EXPECT_EQ(cache.UpdateImageRecord("a.jpg", {"fp1", 640, 480}), 0);  // unchanged
  ASSERT_TRUE(cache.ReadImageRecord("a.jpg").has_value());
  EXPECT_EQ(cache.ReadImageRecord("a.jpg")->fingerprint, "fp1");
  EXPECT_EQ(cache.UpdateImageRecord("a.jpg", {"fp2", 800, 600}), 1);  // replaced: its pair dropped
  EXPECT_FALSE(cache.Read("a.jpg", "b.jpg").has_value());
  EXPECT_EQ(cache.ReadImageRecord("a.jpg")->width, 800);
}

TEST(MatchCache, StateIsWrittenOnceAndKept) {
  testing::TempDir dir;
  MatchCache first(dir.File("c"), {"s", ""});
  EXPECT_EQ(first.ReadState("precision"), "");
  EXPECT_EQ(first.WriteStateOnce("precision", "bfloat16"), "bfloat16");
  MatchCache second(dir.File("c"), {"s", ""});
  EXPECT_EQ(second.WriteStateOnce("precision", "float32"), "bfloat16");  // the first one's stays
  second.WriteState("merged", "x");
  EXPECT_EQ(first.ReadState("merged"), "x");
}

}  // namespace
}  // namespace rgm
