#include "train/flow_eval.h"

#include <cmath>
#include <opencv2/imgproc.hpp>

#include "matcher/flow_io.h"
#include "train/datasets.h"
#include "train/sources.h"
#include "train/trainer.h"
#include "util/image_io.h"
#include "util/logging.h"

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

// The end-point error as a heat map (black 0 px, white >= max_epe), invalid
// ground truth in blue. BGR.
cv::Mat ErrorImage(const cv::Mat& epe, const cv::Mat& valid, double max_epe) {
  cv::Mat gray;
  epe.convertTo(gray, CV_8U, 255.0 / max_epe);  // saturating
  cv::Mat out;
  cv::applyColorMap(gray, out, cv::COLORMAP_INFERNO);
  out.setTo(cv::Scalar(160, 60, 0), valid == 0);
  return out;
}

}  // namespace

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

cv::Mat EndPointError(const cv::Mat& flow, const cv::Mat& gt) {
  cv::Mat epe(flow.size(), CV_32F);
  for (int y = 0; y < flow.rows; ++y) {
    for (int x = 0; x < flow.cols; ++x) {
      const cv::Vec2f d = flow.at<cv::Vec2f>(y, x) - gt.at<cv::Vec2f>(y, x);
      epe.at<float>(y, x) = std::hypot(d[0], d[1]);
    }
  }
  return epe;
}

FlowEvaluation EvaluateFlowPair(const DenseMatch& match, const cv::Mat& gt, const cv::Mat& valid, double certain_from) {
  FlowEvaluation e;
  const auto gt_t = FlowTensor(gt), valid_t = MaskTensor(valid);
  e.metrics = ComputeFlowMetrics(FlowTensor(match.flow_ab), gt_t, valid_t);
  e.zero = ComputeFlowMetrics(torch::zeros_like(gt_t), gt_t, valid_t);
  e.epe = EndPointError(match.flow_ab, gt);
  std::vector<std::pair<float, float>> px;  // (certainty, error)
  for (int y = 0; y < e.epe.rows; ++y) {
    for (int x = 0; x < e.epe.cols; ++x) {
      if (valid.at<uint8_t>(y, x)) px.emplace_back(match.certainty_ab.at<float>(y, x), e.epe.at<float>(y, x));
    }
  }
  if (!px.empty()) e.ranking = RankByCertainty(std::move(px), certain_from);
  return e;
}

FlowEvaluation EvaluateSyntheticFlow(DenseMatcherInterface& matcher, int pairs) {
  TrainOptions t;
  t.validation_pairs = pairs;
  const TrainingData data = MakeTrainingData(t);
  FlowEvaluation e;
  int index = 0;
  for (const FlowBatch& b : data.validation) {
    for (int64_t i = 0; i < b.image0.size(0); ++i, ++index) {
      const cv::Mat a = TensorToImage(b.image0[i]), c = TensorToImage(b.image1[i]);
      cv::Mat abgr, cbgr;
      cv::cvtColor(a, abgr, cv::COLOR_RGB2BGR);
      cv::cvtColor(c, cbgr, cv::COLOR_RGB2BGR);
      // Names unique per pair: the matcher keeps features per image name.
      const std::string name = "synthetic/" + std::to_string(index);
      const DenseMatch m = matcher.Match({name + "/a", abgr}, {name + "/b", cbgr});
      const torch::Tensor gt = b.flow.slice(0, i, i + 1), visible = b.visible.slice(0, i, i + 1);
      Accumulate(&e.metrics, ComputeFlowMetrics(FlowTensor(m.flow_ab), gt, visible));
      Accumulate(&e.zero, ComputeFlowMetrics(torch::zeros_like(gt), gt, visible));
    }
  }
  Normalise(&e.metrics);
  Normalise(&e.zero);
  return e;
}

cv::Mat FlowEvaluationPicture(const cv::Mat& a, const cv::Mat& b, const cv::Mat& flow, const cv::Mat& gt,
                              const cv::Mat& valid, const cv::Mat& epe) {
  double max_flow = 1.0;
  for (int y = 0; y < gt.rows; ++y) {
    for (int x = 0; x < gt.cols; ++x) {
      const cv::Vec2f f = gt.at<cv::Vec2f>(y, x);
      if (valid.at<uint8_t>(y, x)) max_flow = std::max<double>(max_flow, std::hypot(f[0], f[1]));
    }
  }
  cv::Mat gt_shown = FlowToColor(gt, max_flow);
  gt_shown.setTo(cv::Scalar(0, 0, 0), valid == 0);
  auto bgr = [&](const cv::Mat& m) {
    cv::Mat c = ToRgb8(m), out;
    cv::cvtColor(c, out, cv::COLOR_RGB2BGR);
    if (out.size() != a.size()) cv::resize(out, out, a.size(), 0, 0, cv::INTER_AREA);
    return out;
  };
  cv::Mat top, bottom, panel, blank = cv::Mat::zeros(a.size(), CV_8UC3);
  cv::hconcat(std::vector<cv::Mat>{bgr(a), gt_shown, FlowToColor(flow, max_flow)}, top);
  cv::hconcat(std::vector<cv::Mat>{bgr(b), blank, ErrorImage(epe, valid, 10.0)}, bottom);
  cv::vconcat(top, bottom, panel);
  return panel;
}

}  // namespace rgm
