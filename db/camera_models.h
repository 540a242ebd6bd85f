// COLMAP 3.8's camera models: ids, names, parameter layouts, default
// initialisation, and the image <-> normalised camera plane mapping used by
// geometric verification (distortion inverted iteratively, as COLMAP does).
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

namespace rgm {

enum class CameraModelId : int {
  kSimplePinhole = 0,
  kPinhole = 1,
  kSimpleRadial = 2,
  kRadial = 3,
  kOpenCV = 4,
  kOpenCVFisheye = 5,
  kFullOpenCV = 6,
  kFOV = 7,
  kSimpleRadialFisheye = 8,
  kRadialFisheye = 9,
  kThinPrismFisheye = 10,
};

struct CameraModelInfo {
  CameraModelId id;
  const char* name;
  int num_params;
  const char* params_info;  // e.g. "f, cx, cy, k"
};

const std::vector<CameraModelInfo>& CameraModels();
// Throws UserError for unknown names / ids.
const CameraModelInfo& CameraModelByName(const std::string& name);
const CameraModelInfo& CameraModelById(int id);

// Where a model's parameters sit: fx and fy (the same index for one focal
// length), the principal point, and the first distortion parameter (the
// rest follow it).
struct CameraParamLayout {
  int fx, fy, cx, cy, extra;
};
CameraParamLayout ParamLayoutOf(int model_id);

struct Camera {
  int64_t camera_id = -1;
  int model_id = static_cast<int>(CameraModelId::kSimpleRadial);
  int64_t width = 0;
  int64_t height = 0;
  std::vector<double> params;
  bool prior_focal_length = false;

  // Mean focal length (f, or (fx + fy) / 2).
  double MeanFocalLength() const;
  // Sets f (or fx and fy).
  void SetFocalLength(double f);
  // Image pixel (COLMAP convention, first centre at 0.5) -> normalised
  // camera plane, undistorted.
  Eigen::Vector2d ImageToWorld(const Eigen::Vector2d& image) const;
  Eigen::Vector2d WorldToImage(const Eigen::Vector2d& world) const;
  // A pixel threshold expressed on the normalised plane.
  double ImageToWorldThreshold(double threshold) const { return threshold / MeanFocalLength(); }
  // The calibration matrix of the pinhole part.
  Eigen::Matrix3d CalibrationMatrix() const;
};

// COLMAP's initialisation: the focal length, the principal point at the
// image centre, every distortion parameter zero (FOV's omega at 1e-2).
Camera MakeCamera(int model_id, int64_t width, int64_t height, double focal_length);

// Parses a comma-separated parameter list for a model (UserError on a wrong count).
std::vector<double> ParseCameraParams(const std::string& text, int model_id);

}  // namespace rgm
