#include "db/camera_models.h"

#include <gtest/gtest.h>

#include "util/logging.h"

namespace rgm {
namespace {

TEST(CameraModels, IdsAndParameterCountsAreColmaps) {
  EXPECT_EQ(static_cast<int>(CameraModelByName("SIMPLE_PINHOLE").id), 0);
  EXPECT_EQ(static_cast<int>(CameraModelByName("SIMPLE_RADIAL").id), 2);
  EXPECT_EQ(static_cast<int>(CameraModelByName("OPENCV").id), 4);
  EXPECT_EQ(static_cast<int>(CameraModelByName("THIN_PRISM_FISHEYE").id), 10);
  EXPECT_EQ(CameraModelByName("FULL_OPENCV").num_params, 12);
  EXPECT_EQ(CameraModels().size(), 11u);
  EXPECT_THROW(CameraModelByName("NOPE"), UserError);
}

TEST(CameraModels, DefaultInitialisation) {
  const Camera c = MakeCamera(2, 640, 480, 1.2 * 640);
  EXPECT_EQ(c.params, (std::vector<double>{768, 320, 240, 0}));
  const Camera fov = MakeCamera(7, 100, 50, 10);
  EXPECT_DOUBLE_EQ(fov.params[4], 1e-2);
}

TEST(CameraModels, ImageToWorldInvertsWorldToImageForEveryModel) {
  for (const auto& info : CameraModels()) {
    Camera c = MakeCamera(static_cast<int>(info.id), 800, 600, 700);
    // Mild distortion in every extra parameter.
    const std::string name = info.name;
    const bool one_focal = name == "SIMPLE_PINHOLE" || name == "SIMPLE_RADIAL" || name == "RADIAL" ||
                           name == "SIMPLE_RADIAL_FISHEYE" || name == "RADIAL_FISHEYE";
    for (size_t k = one_focal ? 3 : 4; k < c.params.size(); ++k) {
      c.params[k] = info.id == CameraModelId::kFOV ? 0.3 : 0.01 * (k % 3 + 1);
    }
    for (double x : {-0.4, 0.0, 0.3}) {
      for (double y : {-0.2, 0.1, 0.35}) {
        const Eigen::Vector2d w(x, y);
        const Eigen::Vector2d back = c.ImageToWorld(c.WorldToImage(w));
        EXPECT_NEAR(back.x(), x, 1e-6) << info.name;
        EXPECT_NEAR(back.y(), y, 1e-6) << info.name;
      }
    }
  }
}

TEST(CameraModels, ParseParamsChecksTheCount) {
  EXPECT_EQ(ParseCameraParams("1,2,3,0.1", 2).size(), 4u);
  EXPECT_THROW(ParseCameraParams("1,2,3", 2), UserError);
  EXPECT_THROW(ParseCameraParams("1,x,3,4", 2), UserError);
}

}  // namespace
}  // namespace rgm
