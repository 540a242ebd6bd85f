// rgm eval flow: AEPE and PCK of the dense matcher against ground truth.
#include <cstring>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "matcher/flow_io.h"
#include "plugin/commands.h"
#include "plugin/option_groups.h"
#include "synth/photo_bank.h"
#include "train/datasets.h"
#include "train/loss.h"
#include "train/sources.h"
#include "util/image_io.h"
#include "util/logging.h"

namespace fs = std::filesystem;

namespace rgm {
namespace {

torch::Tensor FlowTensor(const cv::Mat& flow) {
  cv::Mat c = flow.isContinuous() ? flow : flow.clone();
  return torch::from_blob(c.data, {c.rows, c.cols, 2}, torch::kFloat32).clone().permute({2, 0, 1}).unsqueeze(0);
}

torch::Tensor MaskTensor(const cv::Mat& valid) {
  cv::Mat c = valid.isContinuous() ? valid : valid.clone();
  return torch::from_blob(c.data, {1, c.rows, c.cols}, torch::kUInt8).clone().to(torch::kFloat32);
}

// Ground truth from a homography mapping image-1 pixels to image-2 pixels;
// valid where the target lies inside image 2.
cv::Mat FlowFromHomography(const cv::Mat& H, const cv::Size& size1, const cv::Size& size2, cv::Mat* valid) {
  cv::Mat flow(size1, CV_32FC2);
  *valid = cv::Mat::zeros(size1, CV_8U);
  const cv::Matx33d h(H);
  for (int y = 0; y < size1.height; ++y) {
    for (int x = 0; x < size1.width; ++x) {
      const cv::Vec3d q = h * cv::Vec3d(x, y, 1);
      const double qx = q[0] / q[2], qy = q[1] / q[2];
      flow.at<cv::Vec2f>(y, x) = cv::Vec2f(static_cast<float>(qx - x), static_cast<float>(qy - y));
      if (qx >= 0 && qy >= 0 && qx <= size2.width - 1 && qy <= size2.height - 1) valid->at<uint8_t>(y, x) = 1;
    }
  }
  return flow;
}

cv::Mat ReadHomography(const std::string& path) {
  cv::FileStorage fs;
  try {
    fs.open(path, cv::FileStorage::READ);
  } catch (const cv::Exception&) {
  }
  if (!fs.isOpened()) RGM_USER_ERROR << path << ": cannot read the homography (OpenCV FileStorage XML/YAML)";
  cv::Mat H;
  for (auto it = fs.root().begin(); it != fs.root().end(); ++it) {
    (*it) >> H;
    if (!H.empty()) break;
  }
  if (H.rows != 3 || H.cols != 3) RGM_USER_ERROR << path << ": holds no 3x3 matrix";
  H.convertTo(H, CV_64F);
  return H;
}

void PrintRow(const std::string& name, const FlowMetrics& m, const FlowMetrics& zero) {
  std::cout << std::fixed << std::setprecision(2) << name << "  AEPE " << m.epe << " px  PCK-1/3/5 " << 100 * m.pck1
            << " / " << 100 * m.pck3 << " / " << 100 * m.pck5 << " %   (zero flow: AEPE " << zero.epe << ", PCK-5 "
            << 100 * zero.pck5 << " %)  [" << m.count << " valid px]" << std::endl;
}

}  // namespace

int RunEval(int argc, char** argv) {
  if (argc < 3 || std::strcmp(argv[2], "flow") != 0) {
    if (argc >= 3 && (!std::strcmp(argv[2], "--help") || !std::strcmp(argv[2], "-h"))) {
      std::cout << "rgm eval flow [options]   dense-matching accuracy against ground truth (--help)\n";
      return 0;
    }
    RGM_USER_ERROR << "usage: rgm eval flow [options] (see rgm eval flow --help)";
  }
  std::string image1, image2, flo, kitti, homography;
  int synthetic = 0;
  DenseMatcherOptions matcher_options;
  OptionParser p("rgm eval flow (--image1 A --image2 B (--flo F | --kitti_flow K | --homography H) | --synthetic N)\n\n"
                 "AEPE and PCK-1/3/5 of the matcher's flow A->B at the original resolution against a .flo file,\n"
                 "a KITTI 16-bit flow PNG or a homography (OpenCV XML); or on N held-out synthetic pairs (photos\n"
                 "and seeds that training never sees). Zero flow is printed beside as the baseline.");
  p.Add("image1", &image1, "first image");
  p.Add("image2", &image2, "second image");
  p.Add("flo", &flo, "ground truth: Middlebury .flo");
  p.Add("kitti_flow", &kitti, "ground truth: KITTI flow PNG");
  p.Add("homography", &homography, "ground truth: homography image1 -> image2 (OpenCV FileStorage)");
  p.Add("synthetic", &synthetic, "evaluate on this many held-out synthetic pairs instead");
  AddMatcherOptions(p, &matcher_options);
  if (!p.Parse(argc, argv, 3)) return 0;
  auto matcher_ptr = MakeMatcher(matcher_options);
  RGMDenseMatcher& matcher = *matcher_ptr;
  LOG_INFO << "matcher: " << matcher.Describe();

  if (synthetic > 0) {
    TrainOptions t;
    t.validation_pairs = synthetic;
    const TrainingData data = MakeTrainingData(t);
    FlowMetrics total, zero_total;
    auto add = [](FlowMetrics& acc, const FlowMetrics& m) {
      acc.epe += m.epe * m.count;
      acc.pck1 += m.pck1 * m.count;
      acc.pck3 += m.pck3 * m.count;
      acc.pck5 += m.pck5 * m.count;
      acc.count += m.count;
    };
    for (const FlowBatch& b : data.validation) {
      for (int64_t i = 0; i < b.image0.size(0); ++i) {
        const cv::Mat a = TensorToImage(b.image0[i]), c = TensorToImage(b.image1[i]);
        cv::Mat abgr, cbgr;
        cv::cvtColor(a, abgr, cv::COLOR_RGB2BGR);
        cv::cvtColor(c, cbgr, cv::COLOR_RGB2BGR);
        const DenseMatch m = matcher.Match({"a", abgr}, {"b", cbgr});
        add(total, ComputeFlowMetrics(FlowTensor(m.flow_ab), b.flow.slice(0, i, i + 1), b.valid.slice(0, i, i + 1)));
        add(zero_total, ComputeFlowMetrics(torch::zeros_like(b.flow.slice(0, i, i + 1)), b.flow.slice(0, i, i + 1),
                                           b.valid.slice(0, i, i + 1)));
      }
    }
    for (FlowMetrics* m : {&total, &zero_total}) {
      if (m->count == 0) continue;
      m->epe /= m->count;
      m->pck1 /= m->count;
      m->pck3 /= m->count;
      m->pck5 /= m->count;
    }
    PrintRow("synthetic (" + std::to_string(synthetic) + " held-out pairs)", total, zero_total);
    return 0;
  }

  if (image1.empty() || image2.empty()) RGM_USER_ERROR << "give --image1 and --image2 (or --synthetic N)";
  const int sources = !flo.empty() + !kitti.empty() + !homography.empty();
  if (sources != 1) RGM_USER_ERROR << "give exactly one of --flo, --kitti_flow, --homography";
  const cv::Mat a = ReadImage(image1), b = ReadImage(image2);
  cv::Mat gt, valid;
  if (!flo.empty()) {
    gt = ReadFlo(flo);
    valid = cv::Mat::ones(gt.size(), CV_8U);
  } else if (!kitti.empty()) {
    gt = ReadKittiFlow(kitti, &valid);
  } else {
    gt = FlowFromHomography(ReadHomography(homography), a.size(), b.size(), &valid);
  }
  if (gt.size() != a.size()) {
    RGM_USER_ERROR << "ground truth is " << gt.cols << "x" << gt.rows << " but " << image1 << " is " << a.cols << "x"
                   << a.rows;
  }
  const DenseMatch m = matcher.Match({image1, a}, {image2, b});
  const auto gt_t = FlowTensor(gt), valid_t = MaskTensor(valid);
  PrintRow(fs::path(image1).filename().string(), ComputeFlowMetrics(FlowTensor(m.flow_ab), gt_t, valid_t),
           ComputeFlowMetrics(torch::zeros_like(gt_t), gt_t, valid_t));
  return 0;
}

}  // namespace rgm
