// DenseMatch and FlowField (matcher/dense_matcher.h): a pair's flow and
// certainty read at any point of the original image, and made full size.
#include <opencv2/imgproc.hpp>

#include "matcher/dense_matcher.h"
#include "matcher/local_geometry.h"
#include "util/logging.h"

namespace rgm {

FlowField::FlowField(cv::Mat flow, cv::Mat certainty)
    : flow_(std::move(flow)), certainty_(std::move(certainty)), size_ref_(flow_.size()) {}

FlowField::FlowField(cv::Mat work_flow, cv::Mat work_certainty, cv::Size size_ref, cv::Size work_ref,
                     cv::Size size_tgt, cv::Size work_tgt)
    : flow_(std::move(work_flow)),
      certainty_(std::move(work_certainty)),
      working_(true),
      size_ref_(size_ref),
      sx_ref_(static_cast<double>(work_ref.width) / size_ref.width),
      sy_ref_(static_cast<double>(work_ref.height) / size_ref.height),
      sx_tgt_(static_cast<double>(work_tgt.width) / size_tgt.width),
      sy_tgt_(static_cast<double>(work_tgt.height) / size_tgt.height),
      work_ref_(work_ref) {}

FlowField::FlowField(std::shared_ptr<const FlowField> inner, const cv::Matx33d& inner_from_ref,
                     const cv::Matx33d& tgt_from_inner, cv::Size size_ref)
    : size_ref_(size_ref), inner_(std::move(inner)), inner_from_ref_(inner_from_ref), tgt_from_inner_(tgt_from_inner) {}

namespace {
cv::Point2d Apply(const cv::Matx33d& h, double x, double y) {
  const cv::Vec3d v = h * cv::Vec3d(x, y, 1.0);
  return {v[0] / v[2], v[1] / v[2]};
}
}  // namespace

cv::Vec2f FlowField::Flow(float x, float y) const {
  if (inner_) {
    const cv::Point2d c = Apply(inner_from_ref_, x, y);
    const cv::Vec2f f = inner_->Flow(static_cast<float>(c.x), static_cast<float>(c.y));
    const cv::Point2d q = Apply(tgt_from_inner_, c.x + f[0], c.y + f[1]);
    return {static_cast<float>(q.x - x), static_cast<float>(q.y - y)};
  }
  if (!working_) return SampleBilinear<cv::Vec2f>(flow_, x, y);
  // As FlowToOriginal: p_w = (p + 0.5) s_a - 0.5, q = (p_w + f(p_w) + 0.5) / s_b - 0.5.
  const double wx = std::clamp((x + 0.5) * sx_ref_ - 0.5, 0.0, work_ref_.width - 1.0);
  const double wy = std::clamp((y + 0.5) * sy_ref_ - 0.5, 0.0, work_ref_.height - 1.0);
  const cv::Vec2f f = SampleBilinear<cv::Vec2f>(flow_, static_cast<float>(wx), static_cast<float>(wy));
  return {static_cast<float>((wx + f[0] + 0.5) / sx_tgt_ - 0.5 - x), static_cast<float>((wy + f[1] + 0.5) / sy_tgt_ - 0.5 - y)};
}

float FlowField::Certainty(float x, float y) const {
  const int ix = std::clamp(static_cast<int>(std::lround(x)), 0, size_ref_.width - 1);
  const int iy = std::clamp(static_cast<int>(std::lround(y)), 0, size_ref_.height - 1);
  if (inner_) {
    const cv::Point2d c = Apply(inner_from_ref_, ix, iy);
    const cv::Size s = inner_->size();
    if (!(c.x >= -0.5 && c.y >= -0.5 && c.x <= s.width - 0.5 && c.y <= s.height - 0.5)) return 0.0f;
    return inner_->Certainty(static_cast<float>(c.x), static_cast<float>(c.y));
  }
  if (!working_) return certainty_.at<float>(iy, ix);
  const double wx = std::clamp((ix + 0.5) * sx_ref_ - 0.5, 0.0, work_ref_.width - 1.0);
  const double wy = std::clamp((iy + 0.5) * sy_ref_ - 0.5, 0.0, work_ref_.height - 1.0);
  return SampleBilinear<float>(certainty_, static_cast<float>(wx), static_cast<float>(wy));
}

cv::Matx22f FlowField::Jacobian(float x, float y, float step) const {
  if (!working_ && !inner_) return FlowJacobian(flow_, x, y, step);
  return FlowJacobianAt([&](int ix, int iy) { return Flow(static_cast<float>(ix), static_cast<float>(iy)); },
                        size_ref_.width, size_ref_.height, x, y, step);
}

FlowField DenseMatch::ab() const {
  if (!flow_ab.empty()) return {flow_ab, certainty_ab};
  if (canvas) return {std::make_shared<const FlowField>(canvas->ab()), canvas_from_a, canvas_from_b.inv(), size_a};
  return {work_flow_ab, work_certainty_ab, size_a, work_a, size_b, work_b};
}

FlowField DenseMatch::ba() const {
  if (!flow_ba.empty()) return {flow_ba, certainty_ba};
  if (canvas) return {std::make_shared<const FlowField>(canvas->ba()), canvas_from_b, canvas_from_a.inv(), size_b};
  return {work_flow_ba, work_certainty_ba, size_b, work_b, size_a, work_a};
}

void DenseMatch::MakeFullResolution() {
  const auto fill = [](const FlowField& field, cv::Mat* flow, cv::Mat* certainty) {
    const cv::Size size = field.size();
    flow->create(size, CV_32FC2);
    certainty->create(size, CV_32F);
    for (int y = 0; y < size.height; ++y) {
      auto* f = flow->ptr<cv::Vec2f>(y);
      auto* c = certainty->ptr<float>(y);
      for (int x = 0; x < size.width; ++x) {
        f[x] = field.Flow(static_cast<float>(x), static_cast<float>(y));
        c[x] = field.Certainty(static_cast<float>(x), static_cast<float>(y));
      }
    }
  };
  if (flow_ab.empty() && (!work_flow_ab.empty() || canvas)) fill(ab(), &flow_ab, &certainty_ab);
  if (flow_ba.empty() && (!work_flow_ba.empty() || canvas)) fill(ba(), &flow_ba, &certainty_ba);
}

}  // namespace rgm
