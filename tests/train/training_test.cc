#include <gtest/gtest.h>

#include <filesystem>
#include <opencv2/imgproc.hpp>

#include "matcher/dense_matcher.h"
#include "network/weights.h"
#include "synth/homography_pairs.h"
#include "synth/scene.h"
#include "tests/support/test_util.h"
#include "train/datasets.h"
#include "train/loss.h"
#include "train/sources.h"
#include "train/trainer.h"
#include "util/image_io.h"

namespace rgm {
namespace {

// A folder of procedural "photos" for the photo bank.
void WritePhotos(const std::string& folder, int count) {
  std::filesystem::create_directories(folder);
  std::mt19937 rng(5);
  for (int i = 0; i < count; ++i) {
    cv::Mat bgr;
    cv::cvtColor(ProceduralTexture(rng, 400), bgr, cv::COLOR_RGB2BGR);
    WriteImage(folder + "/photo" + std::to_string(i) + ".png", bgr);
  }
}

// Two 64x96 homography pairs cut from `photos` procedural textures.
FlowBatch TwoHomographyPairs(uint32_t seed, int photos) {
  std::mt19937 rng(seed);
  std::vector<cv::Mat> textures;
  for (int i = 0; i < photos; ++i) textures.push_back(ProceduralTexture(rng, 400));
  PhotoBank bank(textures);
  HomographyPairOptions hp;
  hp.height = 64;
  hp.width = 96;
  HomographyPairGenerator gen(&bank, hp);
  return ToBatch({gen.Sample(rng), gen.Sample(rng)});
}

TrainOptions TinyRun(const std::string& dir) {
  TrainOptions o;
  o.preset = "tiny";
  o.output_path = dir + "/run";
  o.photo_folders = {dir + "/photos"};
  o.batch_size = 2;
  o.height = 64;
  o.width = 96;
  o.max_steps = 6;
  o.checkpoint_every = 100;
  o.validate_every = 0;
  o.validation_pairs = 2;
  o.threads = 1;
  return o;
}

std::map<std::string, torch::Tensor> Weights(const std::string& path) {
  const WeightsFile f = ReadWeightsFile(path);
  std::map<std::string, torch::Tensor> m;
  for (const auto& [k, v] : f.tensors) m[k] = v;
  return m;
}

TEST(Training, StepsOnAFixedBatchReduceTheLoss) {
  torch::manual_seed(0);
  const FlowBatch batch = TwoHomographyPairs(1, 2);
  MatcherNet net(PresetOptions("tiny"));
  torch::optim::AdamW opt(net->matcher->parameters(), torch::optim::AdamWOptions(1e-3));
  double first = 0, last = 0;
  for (int step = 0; step < 40; ++step) {
    const RGMOutput out = net->matcher->forward(batch.image0, batch.image1, {2, 2, 1}, true);
    auto loss = SequenceLoss(out.flow_preds, batch.flow, batch.valid);
    opt.zero_grad();
    loss.backward();
    opt.step();
    if (step == 0) first = loss.item<double>();
    last = loss.item<double>();
  }
  EXPECT_LT(last, 0.7 * first);
}

TEST(Training, CertaintyRankingCountsTiesAtTheirMean) {
  // A binary mask: four certain pixels (errors 1, 1, 5, 5), four not (9 each).
  // The most certain quarter is 2 of the 4 tied ones: expected error 3, PCK-3 50 %.
  const CertaintyRanking binary =
      RankByCertainty({{1.f, 1.f}, {0.f, 9.f}, {1.f, 5.f}, {0.f, 9.f}, {1.f, 1.f}, {0.f, 9.f}, {1.f, 5.f}, {0.f, 9.f}});
  EXPECT_DOUBLE_EQ(binary.certain_fraction, 0.5);
  EXPECT_DOUBLE_EQ(binary.certain_epe, 3.0);
  EXPECT_DOUBLE_EQ(binary.top_quarter_epe, 3.0);
  EXPECT_DOUBLE_EQ(binary.top_quarter_pck3, 0.5);
  // Graded: the quarter is the two most certain.
  const CertaintyRanking graded =
      RankByCertainty({{0.9f, 1.f}, {0.1f, 9.f}, {0.4f, 5.f}, {0.2f, 9.f}, {0.8f, 2.f}, {0.3f, 9.f}, {0.45f, 5.f}, {0.f, 9.f}});
  EXPECT_DOUBLE_EQ(graded.certain_fraction, 0.25);
  EXPECT_DOUBLE_EQ(graded.top_quarter_epe, 1.5);
  EXPECT_DOUBLE_EQ(graded.top_quarter_pck3, 1.0);
  EXPECT_TRUE(std::isnan(RankByCertainty({{0.1f, 1.f}}).certain_epe));
  // A calibrated threshold (the model's, not 0.5) decides what is certain; the quarter does not move.
  const CertaintyRanking calibrated =
      RankByCertainty({{0.9f, 1.f}, {0.1f, 9.f}, {0.4f, 5.f}, {0.2f, 9.f}, {0.8f, 2.f}, {0.3f, 9.f}, {0.45f, 5.f}, {0.f, 9.f}}, 0.3);
  EXPECT_DOUBLE_EQ(calibrated.certain_fraction, 0.625);
  EXPECT_DOUBLE_EQ(calibrated.certain_epe, 4.4);
  EXPECT_DOUBLE_EQ(calibrated.top_quarter_epe, 1.5);
}

TEST(Training, ScheduleWarmsUpThenDecays) {
  TrainOptions o;
  o.max_steps = 1000;
  o.lr = 1e-3;
  o.warmup_fraction = 0.1;
  EXPECT_NEAR(ScheduledLearningRate(o, 0), 1e-5, 1e-12);
  EXPECT_NEAR(ScheduledLearningRate(o, 99), 1e-3, 1e-12);
  EXPECT_LT(ScheduledLearningRate(o, 500), 1e-3);
  EXPECT_NEAR(ScheduledLearningRate(o, 1000), o.lr * o.min_lr_fraction, 1e-12);
}

TEST(Training, ResumeContinuesExactlyWhereItStopped) {
  testing::TempDir dir;
  WritePhotos(dir.File("photos"), 3);
  TrainOptions straight = TinyRun(dir.path());
  straight.output_path = dir.File("straight");
  ASSERT_EQ(RunTraining(straight), 0);

  TrainOptions split = TinyRun(dir.path());
  split.output_path = dir.File("split");
  split.stop_after = 3;
  ASSERT_EQ(RunTraining(split), 0);
  EXPECT_EQ(ReadWeightsFile(dir.File("split/checkpoint.rgmw")).meta.at("train.step"), "3");
  split.resume = true;
  ASSERT_EQ(RunTraining(split), 0);
  const WeightsFile done = ReadWeightsFile(dir.File("split/checkpoint.rgmw"));
  EXPECT_EQ(done.meta.at("train.step"), "6");

  // Same weights and the same optimizer moments as the uninterrupted run.
  const auto a = Weights(dir.File("straight/checkpoint.rgmw")), b = Weights(dir.File("split/checkpoint.rgmw"));
  ASSERT_EQ(a.size(), b.size());
  int optim = 0;
  for (const auto& [name, t] : a) {
    ASSERT_TRUE(b.count(name)) << name;
    EXPECT_LT((t - b.at(name)).abs().max().item<double>(), 1e-5) << name;
    optim += name.rfind("optim.", 0) == 0 ? 1 : 0;
  }
  EXPECT_GT(optim, 0);
  EXPECT_TRUE(std::filesystem::exists(dir.File("split/log.csv")));
  EXPECT_TRUE(std::filesystem::exists(dir.File("split/loss.png")));
}

// The wide-baseline source: in-plane rotations past 90 degrees and scale
// changes past 2x, read from the flow itself (the affine map fitted to it).
TEST(Training, WideHomographiesTurnAndZoomFarther) {
  testing::TempDir dir;
  WritePhotos(dir.File("photos"), 3);
  TrainOptions o = TinyRun(dir.path());
  o.height = 128;
  o.width = 160;
  o.data = "homography_wide=1";
  const TrainingData data = MakeTrainingData(o);
  std::mt19937 rng(4);
  int turned = 0, zoomed = 0;
  for (int k = 0; k < 24; ++k) {
    const FlowSample sample = data.train.front()->Sample(rng);
    // Least-squares affine map p -> p + flow(p) over the known pixels.
    cv::Mat A, B;
    for (int y = 0; y < sample.flow.rows; y += 8) {
      for (int x = 0; x < sample.flow.cols; x += 8) {
        if (!sample.valid.at<uint8_t>(y, x)) continue;
        const cv::Vec2f f = sample.flow.at<cv::Vec2f>(y, x);
        A.push_back(cv::Mat(cv::Matx13d(x, y, 1)));
        B.push_back(cv::Mat(cv::Matx12d(x + f[0], y + f[1])));
      }
    }
    if (A.rows < 10) continue;
    cv::Mat M;
    cv::solve(A.reshape(1, A.rows), B.reshape(1, B.rows), M, cv::DECOMP_SVD);  // 3x2
    const double a = M.at<double>(0, 0), c = M.at<double>(0, 1);
    const double angle = std::abs(std::atan2(c, a)) * 180 / M_PI, scale = std::sqrt(std::abs(cv::determinant(M.rowRange(0, 2))));
    turned += angle > 90;
    zoomed += scale > 2 || scale < 0.5;
  }
  EXPECT_GE(turned, 3);
  EXPECT_GE(zoomed, 3);
  // Alone, the source validates on its own held-out photos.
  EXPECT_FALSE(data.validation.empty());
}

// Prefetching, and samples made on several threads (each sample from its own
// seed; homography pairs keep no state), change nothing in what is trained.
TEST(Training, BatchesMadeAheadOrOnSeveralThreadsAreTheBatchesMadeInTurn) {
  testing::TempDir dir;
  WritePhotos(dir.File("photos"), 3);
  TrainOptions ahead = TinyRun(dir.path());
  ahead.max_steps = 3;
  ahead.output_path = dir.File("ahead");
  ahead.prefetch = true;
  TrainOptions in_turn = ahead;
  in_turn.output_path = dir.File("in_turn");
  in_turn.prefetch = false;
  TrainOptions threads = ahead;
  threads.output_path = dir.File("threads");
  threads.data_threads = 2;
  ASSERT_EQ(RunTraining(ahead), 0);
  ASSERT_EQ(RunTraining(in_turn), 0);
  ASSERT_EQ(RunTraining(threads), 0);
  const auto b = Weights(dir.File("in_turn/checkpoint.rgmw"));
  for (const char* run : {"ahead", "threads"}) {
    const auto a = Weights(dir.File(std::string(run) + "/checkpoint.rgmw"));
    ASSERT_EQ(a.size(), b.size());
    for (const auto& [name, t] : a) EXPECT_LT((t - b.at(name)).abs().max().item<double>(), 1e-6) << run << " " << name;
    EXPECT_EQ(ReadWeightsFile(dir.File(std::string(run) + "/checkpoint.rgmw")).meta.at("train.rng"),
              ReadWeightsFile(dir.File("in_turn/checkpoint.rgmw")).meta.at("train.rng"));
  }
}

TEST(Training, Bfloat16GradientsPointWhereFloat32GradientsDo) {
  torch::manual_seed(0);
  const FlowBatch batch = TwoHomographyPairs(3, 1);
  MatcherNet net(PresetOptions("tiny"));
  const auto gradient = [&](bool bfloat16) {
    net->matcher->set_bfloat16(bfloat16);
    net->matcher->zero_grad();
    const RGMOutput out = net->matcher->forward(batch.image0, batch.image1, {2, 2, 1}, true);
    const auto loss = SequenceLoss(out.flow_preds, batch.flow, batch.valid);
    loss.backward();
    std::vector<torch::Tensor> g;
    for (const auto& p : net->matcher->parameters()) {
      if (p.grad().defined()) g.push_back(p.grad().flatten().clone());
    }
    EXPECT_EQ(out.flow.scalar_type(), torch::kFloat32);
    return std::make_pair(loss.item<double>(), torch::cat(g));
  };
  const auto [loss32, g32] = gradient(false);
  const auto [loss16, g16] = gradient(true);
  EXPECT_NE(loss16, loss32) << "the bfloat16 path did not run";
  EXPECT_NEAR(loss16, loss32, 0.02 * loss32);
  const double cosine = (g32 * g16).sum().item<double>() / (g32.norm() * g16.norm()).item<double>();
  EXPECT_GT(cosine, 0.98);
  // The weights stay float32: autocast casts copies, the gradients land on the originals.
  for (const auto& p : net->matcher->parameters()) EXPECT_EQ(p.scalar_type(), torch::kFloat32);
}

TEST(Training, UncertaintyStageLeavesTheMatcherUnchanged) {
  testing::TempDir dir;
  WritePhotos(dir.File("photos"), 3);
  TrainOptions matching = TinyRun(dir.path());
  matching.max_steps = 2;
  ASSERT_EQ(RunTraining(matching), 0);
  TrainOptions uncertainty = TinyRun(dir.path());
  uncertainty.stage = TrainingStage::kUncertainty;
  uncertainty.init_weights = dir.File("run/model.rgmw");
  uncertainty.output_path = dir.File("unc");
  uncertainty.max_steps = 3;
  uncertainty.lr = 1e-2;
  ASSERT_EQ(RunTraining(uncertainty), 0);
  const auto before = Weights(dir.File("run/model.rgmw")), after = Weights(dir.File("unc/model.rgmw"));
  int changed_head = 0;
  for (const auto& [name, t] : before) {
    if (name.rfind("matcher.", 0) == 0) {
      EXPECT_TRUE(torch::equal(t, after.at(name))) << name;
    } else if (!torch::equal(t, after.at(name))) {
      ++changed_head;
    }
  }
  EXPECT_GT(changed_head, 0);
  // The head's calibrated threshold travels in the model file, and the
  // matcher's default thresholds follow it once it uses the head.
  const WeightsFile model = ReadWeightsFile(dir.File("unc/model.rgmw"));
  ASSERT_TRUE(model.meta.count("certainty.threshold"));
  const double threshold = std::stod(model.meta.at("certainty.threshold"));
  EXPECT_GE(threshold, 0.05);
  EXPECT_LE(threshold, 0.95);
  DenseMatcherOptions mo;
  mo.weights_path = dir.File("unc/model.rgmw");
  mo.threads = 1;
  mo.max_image_size = 64;
  EXPECT_DOUBLE_EQ(RGMDenseMatcher(mo).CertaintyThreshold(), threshold);
  mo.certainty = CertaintySource::kForwardBackward;
  EXPECT_DOUBLE_EQ(RGMDenseMatcher(mo).CertaintyThreshold(), 0.5);
}

}  // namespace
}  // namespace rgm
