// Readers of the real datasets a user with access would train on, each a
// FlowSource (random pair, GMFlow spatial + photometric augmentation) over
// the dataset's own folder layout:
//   chairs     FlyingChairs: data/NNNNN_img1.ppm, _img2.ppm, _flow.flo
//              (also FlowNet2's NNNNNNN-img0.ppm, -img1.ppm, -gt.flo)
//   things     FlyingThings3D: frames_cleanpass/TRAIN/*/*/left/NNNN.png,
//              optical_flow/TRAIN/*/*/into_future/left/OpticalFlowIntoFuture_NNNN_L.pfm
//   sintel     MPI Sintel: training/clean/SCENE/frame_NNNN.png, training/flow/SCENE/frame_NNNN.flo
//   kitti      KITTI 2012/2015: training/image_2/NNNNNN_10.png, _11.png,
//              training/flow_occ/NNNNNN_10.png (sparse)
//   tartanair  TartanAir: any folder with image_left/NNNNNN_left.png,
//              depth_left/NNNNNN_left_depth.npy and pose_left.txt (NED poses),
//              with the paper's "TartanAir Sampled" generator: frame intervals
//              15-30, flow from depth and poses, forward-backward valid mask
//   megadepth  MegaDepth-style scene: images/NAME, depths/STEM.npy or .pfm
//              (float32 depth, 0 unknown), sparse/cameras.txt + images.txt (a
//              COLMAP text model, pinhole cameras); pairs of overlap 0.1-0.7,
//              sparse ground truth where the target depth confirms the point
// Each names the folder and the problem when the layout is not found.
#pragma once

#include <memory>
#include <string>

#include "train/datasets.h"

namespace rgm {

// A dataset as a list of pairs, each loadable without augmentation.
class DatasetReader : public FlowSource {
 public:
  DatasetReader(std::string name, std::string root, SpatialAugmentOptions spatial, bool augment)
      : name_(std::move(name)), root_(std::move(root)), spatial_(spatial), augment_(augment) {}
  virtual size_t size() const = 0;
  // Pair `index` at the dataset's resolution, unaugmented; for generators
  // (TartanAir Sampled) the rng draws the interval.
  virtual FlowSample Load(size_t index, std::mt19937& rng) const = 0;
  FlowSample Sample(std::mt19937& rng) override;
  std::string Name() const override { return name_ + "(" + std::to_string(size()) + " pairs)"; }

 protected:
  std::string name_, root_;
  SpatialAugmentOptions spatial_;
  bool augment_;
};

// kind: chairs, things, sintel, kitti, tartanair, megadepth. The spatial
// options give the crop size (sparse is set for kitti and megadepth).
std::shared_ptr<DatasetReader> MakeDatasetReader(const std::string& kind, const std::string& root,
                                                 SpatialAugmentOptions spatial, bool augment = true);


// Float32 2-D .npy arrays (C order), as TartanAir's depth maps.
cv::Mat ReadNpy(const std::string& path);
void WriteNpy(const std::string& path, const cv::Mat& m);

}  // namespace rgm
