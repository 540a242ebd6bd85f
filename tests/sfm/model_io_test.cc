// COLMAP models, text and binary, written and read back: poses, keypoints
// with their points' ids, and points with colour, error and track.
#include <gtest/gtest.h>

#include "sfm/model_io.h"
#include "tests/support/test_util.h"

namespace rgm {
namespace {

Model SmallModel() {
  Model m;
  m.cameras[1] = MakeCamera(static_cast<int>(CameraModelId::kSimpleRadial), 640, 480, 500.0);
  m.cameras[1].camera_id = 1;
  for (int64_t id : {1, 2}) {
    ModelImage im;
    im.image_id = id;
    im.camera_id = 1;
    im.name = "im" + std::to_string(id) + ".png";
    im.qvec = Eigen::Vector4d(0.9, 0.1, -0.2, 0.3).normalized();
    im.tvec = Eigen::Vector3d(0.5 * id, -1, 2);
    im.points2D = {{10.25, 20.5}, {30, 40}, {50.125, 60}};
    im.point3D_ids = {7, -1, 9};
    m.images[id] = im;
  }
  ModelPoint a, b;
  a.point3D_id = 7, a.xyz = {1, 2, 3}, a.rgb = {10, 20, 30}, a.error = 0.5, a.track = {{1, 0}, {2, 0}};
  b.point3D_id = 9, b.xyz = {-1, 0.5, 4}, b.rgb = {200, 100, 0}, b.error = 0.25, b.track = {{1, 2}, {2, 2}};
  a.track_length = b.track_length = 2;
  m.points = {a, b};
  return m;
}

void ExpectSameModel(const Model& m, const Model& r) {
  ASSERT_EQ(r.images.size(), 2u);
  for (const auto& [id, im] : m.images) {
    const ModelImage& got = r.images.at(id);
    EXPECT_EQ(got.name, im.name);
    EXPECT_LT((got.tvec - im.tvec).norm(), 1e-12);
    ASSERT_EQ(got.points2D.size(), 3u);
    EXPECT_EQ(got.point3D_ids, im.point3D_ids);
    EXPECT_EQ(got.num_points3D, 2);
    EXPECT_DOUBLE_EQ(got.points2D[2].x(), 50.125);
  }
  ASSERT_EQ(r.points.size(), 2u);
  EXPECT_EQ(r.points[1].track, m.points[1].track);
  EXPECT_EQ(r.points[1].rgb, m.points[1].rgb);
  EXPECT_EQ(r.points[0].track_length, 2);
  EXPECT_DOUBLE_EQ(r.points[0].error, 0.5);
  EXPECT_LT((r.points[0].xyz - m.points[0].xyz).norm(), 1e-12);
  ASSERT_EQ(r.cameras.size(), 1u);
  EXPECT_EQ(r.cameras.at(1).params, m.cameras.at(1).params);
}

TEST(ModelIo, TextModelWithTracksReadsBackTheSame) {
  const Model m = SmallModel();
  testing::TempDir dir;
  WriteTextModel(m, dir.path());
  ExpectSameModel(m, ReadModel(dir.path()));
}

TEST(ModelIo, BinaryModelWithTracksReadsBackTheSame) {
  const Model m = SmallModel();
  testing::TempDir dir;
  WriteBinaryModel(m, dir.path());
  ExpectSameModel(m, ReadModel(dir.path()));
}

TEST(ModelIo, PosesWithoutKeypointsWriteAnEmptySecondLine) {
  Model m;
  m.cameras[1] = MakeCamera(static_cast<int>(CameraModelId::kPinhole), 100, 80, 90.0);
  m.cameras[1].camera_id = 1;
  ModelImage im;
  im.image_id = 3, im.camera_id = 1, im.name = "x.png";
  m.images[3] = im;
  testing::TempDir dir;
  WriteTextModel(m, dir.path());
  const Model r = ReadModel(dir.path());
  ASSERT_EQ(r.images.size(), 1u);
  EXPECT_TRUE(r.images.at(3).points2D.empty());
  EXPECT_TRUE(r.points.empty());
}

}  // namespace
}  // namespace rgm
