// Accuracy of poses: similarity alignment of camera centres, rotation and
// position errors, relative-pose errors of image pairs and their AUC (the
// protocol of SuperGlue / LoFTR / DKM, reported by the RGM paper).
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <limits>
#include <map>
#include <string>
#include <vector>

#include "sfm/model_io.h"

namespace rgm {

struct Similarity {
  double scale = 1;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  Eigen::Vector3d Apply(const Eigen::Vector3d& x) const { return scale * R * x + t; }
};

// Least-squares similarity mapping src onto dst (Umeyama); needs >= 3 points.
Similarity AlignPoints(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst);

// Angle of a rotation matrix, degrees.
double RotationAngleDeg(const Eigen::Matrix3d& R);
// Angle between two directions, degrees (0 when either is zero).
double AngleBetweenDeg(const Eigen::Vector3d& a, const Eigen::Vector3d& b);

struct AbsoluteErrors {
  int registered = 0;           // images of the ground truth found in the model
  int total = 0;                // images in the ground truth
  std::vector<double> rotation_deg;  // per registered image, after alignment
  std::vector<double> centre_error;  // per registered image, in ground-truth units
  std::vector<std::string> names;    // of those images, in the same order
  double scene_size = 0;        // diagonal of the ground-truth camera centres' bounding box
};
// Aligns the model's camera centres to the ground truth's (matched by image
// name) by a similarity and compares the centres; rotations are compared
// after a robust global rotation between the two sets (the medoid of the
// per-image offsets, refined over the better half).
AbsoluteErrors CompareToGroundTruth(const Model& model, const Model& ground_truth);

// Relative pose error of a pair: max(rotation angle, translation-direction
// angle) between estimated and true cam2_from_cam1.
double RelativePoseError(const Eigen::Matrix3d& R_est, const Eigen::Vector3d& t_est, const Eigen::Matrix3d& R_gt,
                         const Eigen::Vector3d& t_gt, double* rotation_error = nullptr,
                         double* translation_error = nullptr);

// The true relative pose cam2_from_cam1 from two cam_from_world poses.
void RelativePose(const ModelImage& image1, const ModelImage& image2, Eigen::Matrix3d* R, Eigen::Vector3d* t);

// Area under the recall curve of the errors up to each threshold, in
// percent; errors that are infinite (failures) count as misses.
std::vector<double> PoseAuc(std::vector<double> errors, const std::vector<double>& thresholds);

// The relative-pose error of one image pair; infinite when it failed
// (no pose, an unregistered image, too few matches).
struct PairPoseError {
  std::string name1, name2;
  int num_matches = 0;  // matches the pose was estimated from (0: from a model)
  double rotation_deg = std::numeric_limits<double>::infinity();
  double translation_deg = std::numeric_limits<double>::infinity();
  double Error() const { return std::max(rotation_deg, translation_deg); }
};
std::vector<double> Errors(const std::vector<PairPoseError>& pairs);

// Errors of every pair of ground-truth images, from the model's poses
// (pairs with an unregistered image get an infinite error).
std::vector<PairPoseError> PairwisePoseErrors(const Model& model, const Model& ground_truth);

// Per-pair errors as CSV (name1,name2,matches,rotation_deg,translation_deg,error; "inf" for failures).
void WritePairErrors(const std::vector<PairPoseError>& pairs, const std::string& path);
std::vector<PairPoseError> ReadPairErrors(const std::string& path);

double Median(std::vector<double> values);

}  // namespace rgm
