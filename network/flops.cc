#include "network/flops.h"

#include <set>

#include "network/weights.h"

namespace rgm {
namespace {

double Conv(double pixels, int in, int out, int k) { return pixels * in * out * k * k; }

// Distinct integer positions read by the bilinear corners of the L1 ball.
int BallCornerPositions(int r) {
  std::set<std::pair<int, int>> s;
  for (int y = -r; y <= r; ++y)
    for (int x = -r; x <= r; ++x)
      if (std::abs(x) + std::abs(y) <= r)
        for (int a = 0; a <= 1; ++a)
          for (int b = 0; b <= 1; ++b) s.insert({x + a, y + b});
  return static_cast<int>(s.size());
}

double Transformer(double tokens, int c, int layers, int splits, int ffn) {
  const double window = tokens / (splits * splits);
  const double attention = 4.0 * tokens * c * c + 2.0 * tokens * window * c;
  const double mlp = tokens * 6.0 * ffn * c * c;
  return 2.0 /* images */ * layers * (2.0 * attention + mlp);
}

double Update(double p, int corr, int h, int c, int m, int gate_k, int head, bool mask) {
  const int cf = m / 2, cf2 = std::max(1, cf / 2);
  double macs = Conv(p, corr, m, 1) + Conv(p, 2, cf, 7) + Conv(p, cf, cf2, 3) + Conv(p, m + cf2, m - 2, 3);
  macs += Conv(p, h + c + m, 2 * h, gate_k) + Conv(p, h + c + m, h, 3);
  macs += Conv(p, h, head, 3) + Conv(p, head, 2, 3);
  if (mask) macs += Conv(p, h, head, 3) + Conv(p, head, 36, 1);
  return macs;
}

}  // namespace

FlopCount CountMacs(const RGMOptions& o, int64_t H, int64_t W, const std::array<int, 3>& iters, bool bidirectional) {
  FlopCount f;
  const double p2 = (H / 2.0) * (W / 2.0), p4 = p2 / 4, p8 = p4 / 4, full = static_cast<double>(H) * W;
  const int c2 = o.cnn_dims[0], c4 = o.cnn_dims[1], c8 = o.cnn_dims[2];
  // Two images through the pyramid.
  double pyr = Conv(p2, 3, c2, 7) + 2 * Conv(p2, c2, c2, 3);
  pyr += Conv(p4, c2, c4, 3) + Conv(p4, c4, c4, 3) + Conv(p4, c2, c4, 1) + 2 * Conv(p4, c4, c4, 3);
  pyr += Conv(p8, c4, c8, 3) + Conv(p8, c8, c8, 3) + Conv(p8, c4, c8, 1) + 2 * Conv(p8, c8, c8, 3);
  pyr += Conv(p2, c2, o.feature_dims[2], 1) + Conv(p4, c4, o.feature_dims[1], 1) + Conv(p8, c8, o.feature_dims[0], 1);
  f.pyramid = 2 * pyr;
  f.transformers = Transformer(p8, o.feature_dims[0], o.attn_layers[0], o.attn_splits[0], o.ffn_expansion) +
                   Transformer(p4, o.feature_dims[1], o.attn_layers[1], o.attn_splits[1], o.ffn_expansion) +
                   2 * Conv(p4, o.feature_dims[0], o.feature_dims[1], 1);
  const int dirs = bidirectional ? 2 : 1;
  const int win = (2 * o.radii[0] + 1) * (2 * o.radii[0] + 1);
  double corr = p8 * p8 * o.feature_dims[0] + (o.global_init ? 2.0 * p8 * p8 : 0.0);
  corr += iters[0] * p8 * o.corr_levels * win * 4.0;
  corr += iters[1] * p4 * BallCornerPositions(o.radii[1]) * o.feature_dims[1];
  corr += iters[2] * p2 * BallCornerPositions(o.radii[2]) * o.feature_dims[2];
  f.correlation = dirs * corr;
  const int k = o.gru_gate_kernel;
  double ref = Conv(p8, o.feature_dims[0], o.hidden_dims[0] + o.context_dims[0], 1) +
               Conv(p4, o.feature_dims[1], o.context_dims[1], 1) + Conv(p2, o.feature_dims[2], o.context_dims[2], 1);
  ref += iters[0] * Update(p8, o.corr_levels * win, o.hidden_dims[0], o.context_dims[0], o.motion_dims[0], k,
                           o.head_factor * o.hidden_dims[0], false);
  ref += iters[1] * Update(p4, 2 * o.radii[1] * o.radii[1] + 2 * o.radii[1] + 1, o.hidden_dims[1], o.context_dims[1],
                           o.motion_dims[1], k, o.head_factor * o.hidden_dims[1], false);
  ref += iters[2] * Update(p2, 2 * o.radii[2] * o.radii[2] + 2 * o.radii[2] + 1, o.hidden_dims[2], o.context_dims[2],
                           o.motion_dims[2], k, o.head_factor * o.hidden_dims[2], true);
  f.refinement = dirs * ref;
  const int u = o.uncertainty_dims, in = 3 + o.feature_dims[2] + 1;
  const double quarter = full / 4;  // the CNN runs on 2x2 averages
  f.uncertainty = dirs * (Conv(quarter, in, u, 1) + 2 * Conv(quarter, u, u, 3) + Conv(quarter, u, 1, 3));
  return f;
}

int64_t CountParameters(const RGMOptions& o) {
  MatcherNet net(o);
  int64_t n = 0;
  for (const auto& p : net->matcher->parameters()) n += p.numel();
  return n;
}

}  // namespace rgm
