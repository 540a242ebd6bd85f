#include "matcher/sampling.h"

#include <sstream>

#include <torch/torch.h>

#include "util/logging.h"
#include "util/options.h"

namespace rgm {
namespace {

torch::Tensor MatToTensor(const cv::Mat& m, int channels) {
  cv::Mat c = m.isContinuous() ? m : m.clone();
  return torch::from_blob(c.data, {c.rows * c.cols, channels}, torch::kFloat32).clone();
}

// Candidates of one direction: [N, 5] = (x_src, y_src, x_dst, y_dst, certainty)
// in network pixel coordinates.
torch::Tensor Candidates(const cv::Mat& flow, const cv::Mat& certainty, const SamplingOptions& o, int64_t count) {
  auto cert = MatToTensor(certainty, 1).squeeze(1);
  auto weights = torch::where(cert >= o.min_certainty,
                              torch::where(cert > o.certainty_saturation, torch::ones_like(cert), cert),
                              torch::zeros_like(cert));
  if (o.lattice_step > 1) {
    // Keep pixels whose centre is a lattice point: x, y = step/2 (mod step).
    const int64_t s = o.lattice_step;
    auto all = torch::arange(static_cast<int64_t>(flow.rows) * flow.cols, torch::kLong);
    auto on = ((all % flow.cols) % s == s / 2) & ((torch::div(all, flow.cols, "floor") % s) == s / 2);
    weights = weights * on.to(weights.dtype());
  }
  const int64_t available = (weights > 0).sum().item<int64_t>();
  count = std::min(count, available);
  if (count <= 0) return torch::empty({0, 5});
  auto idx = torch::multinomial(weights, count, false);
  auto f = MatToTensor(flow, 2).index_select(0, idx);
  auto x = (idx % flow.cols).to(torch::kFloat32), y = torch::div(idx, flow.cols, "floor").to(torch::kFloat32);
  return torch::stack({x, y, x + f.select(1, 0), y + f.select(1, 1), cert.index_select(0, idx)}, 1);
}

}  // namespace

void SamplingOptions::Check() const {
  CheckOption(num_matches > 0, "Sampling.num_matches", num_matches, "must be positive");
  CheckOption(min_certainty == -1 || (min_certainty >= 0 && min_certainty <= 1), "Sampling.min_certainty",
              min_certainty, "must be in [0, 1] (or -1: the model's threshold)");
  CheckOption(certainty_saturation > 0, "Sampling.certainty_saturation", certainty_saturation,
              "must be positive (above 1: certainties weigh as they are)");
  CheckOption(kde_bandwidth > 0, "Sampling.kde_bandwidth", kde_bandwidth, "must be positive");
  CheckOption(lattice_step >= 0, "Sampling.lattice_step", lattice_step, "must not be negative");
  RGM_CHECK(expansion >= 1 && kde_reference_points > 0) << "SamplingOptions: expansion >= 1, kde_reference_points > 0";
}

std::vector<Correspondence> SampleMatches(const DenseMatch& m, const SamplingOptions& o) {
  RGM_CHECK(o.min_certainty >= 0) << "--Sampling.min_certainty -1 is resolved to the matcher's threshold before sampling";
  torch::manual_seed(o.seed);
  const int64_t per_direction = static_cast<int64_t>(o.num_matches) * (o.balanced ? o.expansion : 1) / 2;
  auto ab = Candidates(m.flow_ab, m.certainty_ab, o, per_direction);
  auto ba = Candidates(m.flow_ba, m.certainty_ba, o, per_direction);
  // B->A candidates as (xA, yA, xB, yB).
  if (ba.size(0) > 0) ba = torch::stack({ba.select(1, 2), ba.select(1, 3), ba.select(1, 0), ba.select(1, 1), ba.select(1, 4)}, 1);
  auto all = torch::cat({ab, ba}, 0);  // [N, 5]
  const int64_t n = all.size(0);
  if (n == 0) return {};
  torch::Tensor chosen;
  const int64_t final_count = std::min<int64_t>(o.num_matches, n);
  if (o.balanced) {
    const double wa = m.flow_ab.cols, ha = m.flow_ab.rows, wb = m.flow_ba.cols, hb = m.flow_ba.rows;
    auto scale = torch::tensor({2.0 / wa, 2.0 / ha, 2.0 / wb, 2.0 / hb}, torch::kFloat32);
    auto x = all.slice(1, 0, 4) * scale - 1.0;  // [N, 4] in [-1, 1]
    torch::Tensor ref = x;
    double factor = 1.0;
    if (n > o.kde_reference_points) {
      ref = x.index_select(0, torch::randperm(n, torch::kLong).slice(0, 0, o.kde_reference_points));
      factor = static_cast<double>(n) / o.kde_reference_points;
    }
    std::vector<torch::Tensor> parts;
    const double inv = -1.0 / (2.0 * o.kde_bandwidth * o.kde_bandwidth);
    for (int64_t s = 0; s < n; s += 2048) {
      auto d2 = torch::cdist(x.slice(0, s, std::min(n, s + 2048)), ref).pow(2);
      parts.push_back((d2 * inv).exp().sum(1) * factor);
    }
    auto density = torch::cat(parts);
    auto p = 1.0 / (density + 1.0);
    p = torch::where(density < o.isolated_density, torch::full_like(p, 1e-7), p);
    chosen = torch::multinomial(p, final_count, false);
  } else {
    chosen = torch::randperm(n, torch::kLong).slice(0, 0, final_count);
  }
  auto picked = all.index_select(0, chosen).contiguous();
  std::vector<Correspondence> out;
  out.reserve(picked.size(0));
  auto acc = picked.accessor<float, 2>();
  for (int64_t i = 0; i < picked.size(0); ++i) {
    out.push_back({ToColmapPixel(acc[i][0]), ToColmapPixel(acc[i][1]), ToColmapPixel(acc[i][2]),
                   ToColmapPixel(acc[i][3]), acc[i][4]});
  }
  return out;
}

std::string SamplingOptions::Fingerprint() const {
  std::ostringstream out;
  out << "n=" << num_matches << " minc=" << min_certainty << " sat=" << certainty_saturation << " bal=" << balanced
      << " bw=" << kde_bandwidth << " exp=" << expansion << " iso=" << isolated_density << " lattice=" << lattice_step
      << " seed=" << seed;
  // Named only when not the default, so that earlier caches keep their key.
  if (kde_reference_points != SamplingOptions().kde_reference_points) out << " kref=" << kde_reference_points;
  return out.str();
}

}  // namespace rgm
