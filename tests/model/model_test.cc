#include <gtest/gtest.h>
#include <xxhash.h>

#include <cstring>
#include <random>
#include <utility>

#include "engine/model/interpolation.h"
#include "engine/model/keyframe_model.h"
#include "engine/model/torch_net.h"
#include "engine/motion/bvh_reader.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

std::uint64_t XXH64_for_test(const std::string& s) {
  return XXH64(s.data(), s.size(), 0);
}

using model_internal::InterpolateBatch;
using model_internal::KeyframeNet;
using model_internal::MakeNetBatch;
using model_internal::NetBatch;

// A small but complete configuration: 2 s windows at 30 fps, 4 kf/s.
ModelConfig SmallConfig(EncoderVariant v, Spacing s) {
  ModelConfig c;
  c.variant = v;
  c.spacing = s;
  c.window.fps = 30;
  c.window.window_s = 2;
  c.window.keyframes_per_s = 4;
  c.codebook_size = 128;
  return c;
}

struct Windows {
  std::vector<float> data;  // n x T x D
  int n = 0, t = 0;
  std::vector<WindowRef> refs() const {
    std::vector<WindowRef> r(n);
    for (int i = 0; i < n; ++i)
      r[i] = {data.data() + static_cast<std::size_t>(i) * t * kFeatureDim, t};
    return r;
  }
};

// n windows of T frames cut from Bandai takes (every 7th take, stride 20).
Windows LoadWindows(int t, int n) {
  Windows w;
  w.t = t;
  const auto files = ::mocapdb::testing::BandaiFiles();
  for (std::size_t i = 0; i < files.size() && w.n < n; i += 7) {
    Result<Motion> m = ReadBvhFile(files[i]);
    EXPECT_TRUE(m.ok());
    Result<PreparedTake> take = PrepareMotion(*m, 30);
    EXPECT_TRUE(take.ok()) << take.status().message();
    for (int start : WindowStarts(take->num_frames, t, 20)) {
      if (w.n == n) break;
      w.data.resize(static_cast<std::size_t>(w.n + 1) * t * kFeatureDim);
      ExtractWindow(*take, start, t,
                    &w.data[static_cast<std::size_t>(w.n) * t * kFeatureDim]);
      ++w.n;
    }
  }
  return w;
}

std::unique_ptr<KeyframeModel> MakeModel(const ModelConfig& c, const Windows& w,
                                         std::uint64_t seed = 1) {
  const FeatureStats stats = ComputeFeatureStats(
      w.data.data(), static_cast<std::int64_t>(w.n) * w.t, kFeatureDim);
  auto m = KeyframeModel::Create(c, stats, seed);
  EXPECT_TRUE(m.ok()) << m.status().message();
  return std::move(m).value();
}

NetBatch RawBatch(const ModelConfig& c, const torch::Tensor& raw,
                  const std::vector<int>& lengths) {
  return MakeNetBatch(c.window, raw, lengths, torch::zeros({kFeatureDim}),
                      torch::ones({kFeatureDim}));
}

TEST(KeyframeTimesTest, LearnedTimesStartAtZeroEndAtOneAndIncrease) {
  const ModelConfig c =
      SmallConfig(EncoderVariant::kTransformerVq, Spacing::kLearned);
  KeyframeNet net(c);
  torch::manual_seed(3);
  // Windows of 60, 45 and 20 frames: 8, 6 and 3 key-frames of the 8 slots.
  const std::vector<int> lengths = {60, 45, 20};
  const NetBatch b = RawBatch(c, torch::zeros({3, 60, kFeatureDim}), lengths);
  const torch::Tensor t = net->Times(5 * torch::randn({3, 7}), b);
  ASSERT_EQ(t.size(1), 8);
  for (int w = 0; w < 3; ++w) {
    const int kf = c.window.KeyframesFor(lengths[w]);
    EXPECT_EQ(t[w][0].item<float>(), 0.0f);
    EXPECT_EQ(t[w][kf - 1].item<float>(), 1.0f) << w;
    for (int i = 1; i < kf; ++i)
      EXPECT_GT(t[w][i].item<float>(), t[w][i - 1].item<float>());
    for (int i = kf; i < 8; ++i) EXPECT_EQ(t[w][i].item<float>(), 2.0f);
  }
}

TEST(KeyframeTimesTest, UniformSpacingIsExact) {
  const ModelConfig c =
      SmallConfig(EncoderVariant::kTransformerVq, Spacing::kUniform);
  KeyframeNet net(c);
  const NetBatch b = RawBatch(c, torch::zeros({2, 60, kFeatureDim}), {60, 30});
  const torch::Tensor t = net->Times(torch::randn({2, 7}), b);
  const auto want8 = UniformKeyframeTimes(8), want4 = UniformKeyframeTimes(4);
  for (int i = 0; i < 8; ++i)
    EXPECT_NEAR(t[0][i].item<float>(), want8[i], 1e-7);
  for (int i = 0; i < 4; ++i)
    EXPECT_NEAR(t[1][i].item<float>(), want4[i], 1e-7);
}

// Random key rows: unit directions, a trajectory of plausible size.
std::vector<float> RandomKeyPoses(int kf, std::mt19937& rng) {
  std::normal_distribution<double> n(0, 1);
  std::vector<float> poses(static_cast<std::size_t>(kf) * kFeatureDim);
  for (int i = 0; i < kf; ++i) {
    float* row = &poses[static_cast<std::size_t>(i) * kFeatureDim];
    for (int c = 0; c < kFeatureBones; ++c) row[c] = static_cast<float>(n(rng));
    for (int b = 0; b < kNumBones; ++b) {
      const Eigen::Vector3d d =
          Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized();
      for (int k = 0; k < 3; ++k)
        row[kFeatureBones + 3 * b + k] = static_cast<float>(d[k]);
    }
  }
  return poses;
}

// The batched LibTorch interpolation equals the Eigen one, windows of
// several lengths in one batch included.
TEST(InterpolationTest, TorchAgreesWithEigen) {
  const ModelConfig c =
      SmallConfig(EncoderVariant::kTransformerVq, Spacing::kLearned);
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(0.05f, 1.0f);
  const std::vector<int> lengths = {60, 41, 17, 60};
  const int batch = static_cast<int>(lengths.size()), kmax = 8, t = 60;
  std::vector<float> poses, times;
  for (int b = 0; b < batch; ++b) {
    const int kf = c.window.KeyframesFor(lengths[b]);
    auto p = RandomKeyPoses(kmax, rng);
    poses.insert(poses.end(), p.begin(), p.end());
    std::vector<float> gaps(kf - 1);
    float sum = 0;
    for (float& g : gaps) sum += (g = u(rng));
    float acc = 0;
    times.push_back(0);
    for (int i = 0; i < kf - 2; ++i) times.push_back(acc += gaps[i] / sum);
    times.push_back(1);
    for (int i = kf; i < kmax; ++i) times.push_back(2);
  }
  const NetBatch nb =
      RawBatch(c, torch::zeros({batch, t, kFeatureDim}), lengths);
  const torch::Tensor out =
      InterpolateBatch(torch::tensor(poses).view({batch, kmax, kFeatureDim}),
                       torch::tensor(times).view({batch, kmax}), nb)
          .contiguous();
  const float* tp = out.data_ptr<float>();
  double worst = 0;
  for (int b = 0; b < batch; ++b) {
    const int n = lengths[b], kf = c.window.KeyframesFor(n);
    std::vector<float> e(static_cast<std::size_t>(n) * kFeatureDim);
    InterpolateKeyframes(&poses[b * kmax * kFeatureDim], &times[b * kmax], kf,
                         n, e.data());
    for (int i = 0; i < n * kFeatureDim; ++i) {
      worst = std::max(
          worst,
          static_cast<double>(std::abs(e[i] - tp[b * t * kFeatureDim + i])));
    }
  }
  EXPECT_LT(worst, 2e-5);
}

// The batched positions equal PositionsFromFeatures with canonical lengths.
TEST(InterpolationTest, TorchPositionsAgreeWithEigen) {
  const Windows w = LoadWindows(60, 4);
  const torch::Tensor raw =
      torch::from_blob(const_cast<float*>(w.data.data()),
                       {w.n, w.t, kFeatureDim}, torch::kFloat);
  const torch::Tensor p = model_internal::PositionsBatch(raw, 30).contiguous();
  std::vector<Eigen::Vector3d> e(static_cast<std::size_t>(w.t) * kNumBodyParts);
  double worst = 0;
  for (int b = 0; b < w.n; ++b) {
    PositionsFromFeatures(
        &w.data[static_cast<std::size_t>(b) * w.t * kFeatureDim], w.t, 30,
        CanonicalBoneLengths(), e.data());
    for (int f = 0; f < w.t; ++f) {
      for (int j = 0; j < kNumBodyParts; ++j) {
        for (int k = 0; k < 3; ++k) {
          worst = std::max(worst, std::abs(e[f * kNumBodyParts + j][k] -
                                           p[b][f][j][k].item<float>()));
        }
      }
    }
  }
  EXPECT_LT(worst, 1e-4);  // leg lengths; float sums over 60 frames
}

// What follows a window's last frame (padding up to the batch's longest
// window) changes nothing of its encoding: the encoder sees its real length.
TEST(KeyframeNetTest, PaddingIsInvisibleToTheEncoder) {
  const Windows w = LoadWindows(60, 2);
  for (EncoderVariant v :
       {EncoderVariant::kTransformerVq, EncoderVariant::kCnnVq}) {
    const ModelConfig c = SmallConfig(v, Spacing::kLearned);
    torch::manual_seed(2);
    KeyframeNet net(c);
    net->eval();
    torch::NoGradGuard no_grad;
    torch::Tensor raw = torch::from_blob(const_cast<float*>(w.data.data()),
                                         {2, 60, kFeatureDim}, torch::kFloat)
                            .clone();
    const NetBatch alone =
        RawBatch(c, raw.narrow(0, 0, 1).narrow(1, 0, 30), {30});
    // The same 30 frames at the head of a 60-frame slot, the rest noise.
    raw[0].narrow(0, 30, 30).normal_();
    const NetBatch padded = RawBatch(c, raw, {30, 60});
    const torch::Tensor a = net->Encode(alone);
    const torch::Tensor b = net->Encode(padded).narrow(0, 0, 1).narrow(1, 0, 4);
    EXPECT_LT((a - b).abs().max().item<float>(), 1e-5) << VariantName(v);
    EXPECT_EQ(a.size(1), c.window.KeyframesFor(30));
  }
}

// Relative paths: each key pose's ground step is in the previous pose's
// heading frame, and the first pose is the window's origin.
TEST(KeyframeNetTest, RelativePathSumsStepsInEachPoseHeadingFrame) {
  ModelConfig c =
      SmallConfig(EncoderVariant::kTransformerVq, Spacing::kUniform);
  c.trajectory = Trajectory::kRelative;
  KeyframeNet net(c);  // mean 0, std 1: normalised = raw
  torch::Tensor steps = torch::randn({1, 4, kFeatureDim});
  const float kHalfTurn = static_cast<float>(M_PI / 2);
  // (ground x, ground z, heading change) per key pose; the first is ignored.
  const float path[4][3] = {
      {5, 5, 1}, {0, 1, kHalfTurn}, {0, 1, 0}, {2, 0, -kHalfTurn}};
  for (int k = 0; k < 4; ++k)
    for (int i = 0; i < 3; ++i) steps[0][k][kFeatureGround + i] = path[k][i];
  const torch::Tensor poses = net->ComposePath(steps);
  // Facing +X after the turn, a step along +Z goes to +X; then +X to -Z.
  const float want[4][3] = {
      {0, 0, 0}, {0, 1, kHalfTurn}, {1, 1, kHalfTurn}, {1, -1, 0}};
  for (int k = 0; k < 4; ++k) {
    for (int i = 0; i < 3; ++i) {
      EXPECT_NEAR(poses[0][k][kFeatureGround + i].item<float>(), want[k][i],
                  1e-5)
          << "pose " << k << " channel " << i;
    }
  }
  EXPECT_TRUE(torch::equal(poses.select(2, kFeatureHeight),
                           steps.select(2, kFeatureHeight)));
  EXPECT_TRUE(torch::equal(
      poses.narrow(2, kFeatureBones, kFeatureDim - kFeatureBones),
      steps.narrow(2, kFeatureBones, kFeatureDim - kFeatureBones)));
}

TEST(KeyframeNetTest, GradientsReachEncoderThroughQuantizerAndTimeLogits) {
  const Windows w = LoadWindows(60, 8);
  ASSERT_EQ(w.n, 8);
  for (EncoderVariant v :
       {EncoderVariant::kTransformerVq, EncoderVariant::kCnnVq}) {
    const ModelConfig c = SmallConfig(v, Spacing::kLearned);
    torch::manual_seed(1);
    KeyframeNet net(c);
    const NetBatch b = RawBatch(c, torch::randn({8, 60, kFeatureDim}),
                                {60, 60, 50, 40, 30, 20, 15, 60});
    auto out = model_internal::RunForward(net, b);
    model_internal::TotalLoss(out, c, 0.0).backward();
    const torch::Tensor enc_grad = c.is_transformer()
                                       ? net->embed->weight.grad()
                                       : net->cnn1->weight.grad();
    ASSERT_TRUE(enc_grad.defined());
    EXPECT_GT(enc_grad.abs().sum().item<double>(), 0) << VariantName(v);
    // The time-logit channel is the last output row of the decoder.
    const torch::Tensor time_grad =
        net->dec2->weight.grad().select(0, kFeatureDim);
    EXPECT_GT(time_grad.abs().sum().item<double>(), 0) << VariantName(v);
    EXPECT_GT(net->codebook.grad().abs().sum().item<double>(), 0);
    EXPECT_TRUE(std::isfinite(out.recon_loss.item<double>()));
  }
}

// Running-mean codes: a code chosen by the same latents every step moves to
// their mean, an unused one keeps its place (for a while), the counts sum to
// the tokens per step; the codebook takes no gradient.
TEST(KeyframeNetTest, EmaCodesAreRunningMeansOfTheirLatents) {
  ModelConfig c =
      SmallConfig(EncoderVariant::kTransformerVq, Spacing::kLearned);
  c.codebook_size = 4;
  c.codebook_ema_decay = 0.5;
  torch::manual_seed(2);
  KeyframeNet net(c);
  EXPECT_FALSE(net->codebook.requires_grad());
  ASSERT_TRUE(net->code_count.defined() && net->code_sum.defined());
  const torch::Tensor start = net->codebook.detach().clone();
  const torch::Tensor z = torch::randn({5, c.channels});
  const torch::Tensor idx = torch::tensor({0, 0, 0, 2, 2}, torch::kLong);
  const auto err = [](const torch::Tensor& a, const torch::Tensor& b) {
    return (a - b).abs().max().item<double>();
  };
  for (int step = 0; step < 5; ++step)
    model_internal::UpdateCodebookEma(net, z, idx);
  // After 5 steps at 0.5 the unused codes' counts are 1/32, far above 1e-5.
  EXPECT_LT(err(net->codebook[1], start[1]), 1e-3);
  EXPECT_LT(err(net->codebook[3], start[3]), 1e-3);
  for (int step = 5; step < 40; ++step)
    model_internal::UpdateCodebookEma(net, z, idx);
  EXPECT_LT(err(net->codebook[0], z.narrow(0, 0, 3).mean(0)), 1e-4);
  EXPECT_LT(err(net->codebook[2], z.narrow(0, 3, 2).mean(0)), 1e-4);
  EXPECT_NEAR(net->code_count.sum().item<double>(), 5.0, 1e-6);
  // A restarted code counts as chosen once, at its new place.
  model_internal::ResetCodes(net, torch::tensor({1}, torch::kLong),
                             z.narrow(0, 4, 1));
  EXPECT_EQ(net->code_count[1].item<float>(), 1.0f);
  EXPECT_LT(err(net->codebook[1], z[4]), 1e-7);
  // One step later it has moved only by the smoothing (~1e-5 relative).
  model_internal::UpdateCodebookEma(net, z, idx);
  EXPECT_LT(err(net->codebook[1], z[4]), 1e-4);
  // Training: the loss does not reach the codebook, the commitment does
  // reach the encoder.
  const NetBatch b =
      RawBatch(c, torch::randn({4, 60, kFeatureDim}), {60, 60, 40, 20});
  auto out = model_internal::RunForward(net, b);
  model_internal::TotalLoss(out, c, 0.0).backward();
  EXPECT_FALSE(net->codebook.grad().defined());
  EXPECT_GT(net->embed->weight.grad().abs().sum().item<double>(), 0);
}

// Every encoder, with its codebook decay: the transformer VQ twice, codes
// moved by gradient, then running means.
constexpr std::pair<EncoderVariant, double> kEveryVariant[] = {
    {EncoderVariant::kTransformerVq, 0.0},
    {EncoderVariant::kTransformerVq, 0.9},
    {EncoderVariant::kTransformerAe, 0.0},
    {EncoderVariant::kCnnVq, 0.0}};

// Reconstruction loss (normalised feature MSE + weighted position MSE)
// after 400 steps on 8 windows of 2 s. Measured (2026-12-15): transformer
// VQ/AE x learned/uniform 0.06-0.16 from 5-7 at the start; the 1D-CNN
// baseline 0.2-0.4. Bounds at about 2x the worst measured.
constexpr double kOverfitLossTransformer = 0.35;
constexpr double kOverfitLossCnn = 0.8;

TEST(KeyframeModelTest, EveryVariantOverfitsEightWindows) {
  SetModelThreads(2);
  const Windows w = LoadWindows(60, 8);
  for (const auto& [v, ema] : kEveryVariant) {
    for (Spacing s : {Spacing::kLearned, Spacing::kUniform}) {
      ModelConfig c = SmallConfig(v, s);
      c.learning_rate = 3e-3;
      c.codebook_ema_decay = ema;
      auto model = MakeModel(c, w);
      const double first = model->Evaluate(w.refs())->recon;
      for (int step = 0; step < 400; ++step) {
        ASSERT_TRUE(model->TrainStep(w.refs(), 0.0).ok());
        if (step % 50 == 49 && c.uses_vq()) {
          ASSERT_TRUE(model->RestartDeadCodes(w.refs()).ok());
        }
      }
      const double last = model->Evaluate(w.refs())->recon;
      std::printf("%s%s/%s: recon %.4f -> %.4f after 400 steps\n",
                  VariantName(v).c_str(), ema > 0 ? " (EMA codes)" : "",
                  SpacingName(s).c_str(), first, last);
      EXPECT_LT(last, 0.2 * first) << VariantName(v) << "/" << SpacingName(s);
      EXPECT_LT(last,
                c.is_transformer() ? kOverfitLossTransformer : kOverfitLossCnn)
          << VariantName(v) << "/" << SpacingName(s);
    }
  }
}

TEST(KeyframeModelTest, EntropyTermPushesSpacingTowardUniform) {
  SetModelThreads(2);
  const Windows w = LoadWindows(60, 16);
  const ModelConfig c =
      SmallConfig(EncoderVariant::kTransformerAe, Spacing::kLearned);
  const int kf = c.window.keyframes();
  auto without = MakeModel(c, w, 5);
  auto with = MakeModel(c, w, 5);
  for (int step = 0; step < 150; ++step) {
    ASSERT_TRUE(without->TrainStep(w.refs(), 0.0).ok());
    ASSERT_TRUE(with->TrainStep(w.refs(), 1.0).ok());
  }
  // Entropy as a fraction of the uniform spacing's.
  const double h0 = without->Evaluate(w.refs())->entropy;
  const double h1 = with->Evaluate(w.refs())->entropy;
  std::printf(
      "spacing entropy: lambda 0 -> %.4f, lambda 1 -> %.4f of uniform\n", h0,
      h1);
  EXPECT_GT(h1, h0);
  EXPECT_GT(h1, 0.995);
  // The times themselves end up nearer uniform than without the term.
  const auto deviation = [&](KeyframeModel& m) {
    Result<KeyframeEncoding> e = m.Encode(w.data.data(), w.n, w.t);
    EXPECT_TRUE(e.ok());
    const auto want = UniformKeyframeTimes(kf);
    double worst = 0;
    for (int i = 0; i < w.n * kf; ++i)
      worst = std::max(worst, std::abs(e->times[i] - want[i % kf]) * 1.0);
    return worst;
  };
  const double d0 = deviation(*without), d1 = deviation(*with);
  std::printf("largest time deviation from uniform: %.3f -> %.3f\n", d0, d1);
  // Measured (2026-12-15): 0.28 without, 0.10 with.
  EXPECT_LT(d1, 0.6 * d0);
}

// The code-usage term: each step reports the entropies it optimises (the
// batch's mean assignment is no more certain than its tokens on average:
// entropy is concave), and training with it spreads the codes chosen.
TEST(KeyframeModelTest, CodeUsageTermSpreadsTheCodesChosen) {
  // One slice per batch: with two, each half-batch spreads on its own.
  SetModelThreads(1);
  const Windows w = LoadWindows(60, 32);
  ModelConfig c =
      SmallConfig(EncoderVariant::kTransformerVq, Spacing::kLearned);
  c.dead_code_restart_steps = 0;
  auto without = MakeModel(c, w, 3);
  c.code_usage_weight = 0.5;
  auto with = MakeModel(c, w, 3);
  for (int step = 0; step < 120; ++step) {
    Result<TrainLosses> l0 = without->TrainStep(w.refs(), 0.0);
    Result<TrainLosses> l1 = with->TrainStep(w.refs(), 0.0);
    ASSERT_TRUE(l0.ok() && l1.ok());
    EXPECT_EQ(l0->code_batch_entropy, 0);  // off: not computed
    EXPECT_GE(l1->code_token_entropy, 0);
    EXPECT_GE(l1->code_batch_entropy, l1->code_token_entropy - 1e-4);
    EXPECT_LE(l1->code_batch_entropy, std::log(128.0) + 1e-4);
  }
  const double p0 = without->MeasureCodebook(w.refs())->perplexity;
  const double p1 = with->MeasureCodebook(w.refs())->perplexity;
  std::printf("code perplexity after 120 steps: %.1f without, %.1f with\n", p0,
              p1);
  // Measured (2026-12-21): seed 3 20.3 without, 28.0 with (x1.38); seed 5
  // 23.2 / 36.2 (x1.56). The bound keeps most of the gain as margin.
  EXPECT_GT(p1, 1.15 * p0);
}

// A model read back from its bytes trains on from its codebook: one step
// moves the codes exactly as the same step moves the original's (running
// means from the same latents). Before, the first step after a load (train
// --resume) re-seeded every code from the batch's latents.
TEST(KeyframeModelTest, ALoadedModelTrainsOnFromItsCodebook) {
  SetModelThreads(1);
  const Windows w = LoadWindows(60, 16);
  ModelConfig c =
      SmallConfig(EncoderVariant::kTransformerVq, Spacing::kLearned);
  c.codebook_ema_decay = 0.99;
  auto model = MakeModel(c, w, 4);
  for (int step = 0; step < 5; ++step)
    ASSERT_TRUE(model->TrainStep(w.refs(), 0.0).ok());
  Result<std::unique_ptr<KeyframeModel>> loaded =
      KeyframeModel::FromBytes(model->ToBytes(), "test");
  ASSERT_TRUE(loaded.ok()) << loaded.status().message();
  ASSERT_TRUE(model->TrainStep(w.refs(), 0.0).ok());
  ASSERT_TRUE((*loaded)->TrainStep(w.refs(), 0.0).ok());
  const std::vector<float> a = model->Codebook(), b = (*loaded)->Codebook();
  ASSERT_EQ(a.size(), b.size());
  double worst = 0;
  for (std::size_t i = 0; i < a.size(); ++i)
    worst = std::max(worst, std::abs(static_cast<double>(a[i]) - b[i]));
  std::printf("largest code difference after one step: %.3g\n", worst);
  // Float order is the same on both (one thread, same batch): measured 0.
  // A re-seed moves codes by the latents' scale (about 1).
  EXPECT_LT(worst, 1e-4);
}

// Rare-code restarts: with the same training, a share re-seeds the unused
// codes and those chosen fewer times than share x an even split; codes at
// or above the mean are never restarted; out-of-range shares are refused.
TEST(KeyframeModelTest, RareCodeShareRestartsRarelyChosenCodes) {
  SetModelThreads(1);
  const Windows w = LoadWindows(60, 16);
  ModelConfig c =
      SmallConfig(EncoderVariant::kTransformerVq, Spacing::kLearned);
  c.codebook_ema_decay = 0.99;
  std::vector<int> restarted;
  for (double share : {0.0, 0.5, 0.999}) {
    c.rare_code_share = share;
    auto model = MakeModel(c, w, 4);
    for (int step = 0; step < 10; ++step)
      ASSERT_TRUE(model->TrainStep(w.refs(), 0.0).ok());
    Result<int> r = model->RestartDeadCodes(w.refs());
    ASSERT_TRUE(r.ok()) << r.status().message();
    restarted.push_back(*r);
  }
  std::printf("codes restarted at share 0 / 0.5 / 0.999: %d / %d / %d\n",
              restarted[0], restarted[1], restarted[2]);
  // Measured (2026-12-21, one thread, seed 4): 36 / 66 / 84 of 128. A larger
  // share restarts a superset by construction; the gaps of 30 and 18 codes
  // are the margin for another CPU's float order.
  EXPECT_LT(restarted[0], restarted[1]);
  EXPECT_LT(restarted[1], restarted[2]);
  // Some code is chosen at least an even share of the time.
  EXPECT_LT(restarted[2], c.codebook_size);
  for (double bad : {-0.1, 1.0}) {
    c.rare_code_share = bad;
    const Status st = ValidateConfig(c);
    EXPECT_FALSE(st.ok());
    EXPECT_NE(st.message().find("rare-code share"), std::string::npos);
  }
}

// A window of any length from the shortest is read from its own frames: a
// 47-frame take reconstructs into 47 frames through 6 key-frames; windows
// outside the model's range are refused.
TEST(KeyframeModelTest, ShortWindowsKeepTheirLength) {
  const Windows w = LoadWindows(60, 2);
  const ModelConfig c =
      SmallConfig(EncoderVariant::kTransformerVq, Spacing::kLearned);
  auto model = MakeModel(c, w);
  std::vector<float> times;
  Result<std::vector<float>> r =
      model->Reconstruct(w.data.data(), 1, 47, &times);
  ASSERT_TRUE(r.ok()) << r.status().message();
  EXPECT_EQ(r->size(), static_cast<std::size_t>(47) * kFeatureDim);
  EXPECT_EQ(times.size(), 6u);
  Result<KeyframeEncoding> e = model->Encode(w.data.data(), 1, 15);
  ASSERT_TRUE(e.ok());
  EXPECT_EQ(e->keyframes, 2);
  EXPECT_EQ(e->latents.size(), 2u * c.channels);
  EXPECT_FALSE(model->Encode(w.data.data(), 1, 14).ok());
  EXPECT_FALSE(model->Encode(w.data.data(), 1, 61).ok());
}

TEST(KeyframeModelTest, SaveLoadGivesBitIdenticalOutputs) {
  const Windows w = LoadWindows(60, 8);
  // The VQ with running-mean codes also stores their counts and sums.
  for (const auto& [v, ema] : kEveryVariant) {
    ModelConfig c = SmallConfig(v, Spacing::kLearned);
    c.codebook_ema_decay = ema;
    auto model = MakeModel(c, w);
    for (int i = 0; i < 5; ++i)
      ASSERT_TRUE(model->TrainStep(w.refs(), 0.1).ok());
    model->set_training_stats(R"({"epochs": 1})");
    const std::string path = ::mocapdb::testing::WriteTempFile("model.mkf", "");
    ASSERT_TRUE(model->Save(path).ok());
    Result<std::unique_ptr<KeyframeModel>> loaded = KeyframeModel::Load(path);
    ASSERT_TRUE(loaded.ok()) << loaded.status().message();
    EXPECT_EQ((*loaded)->training_stats(), R"({"epochs":1})");
    const auto a = model->Encode(w.data.data(), w.n, w.t);
    const auto b = (*loaded)->Encode(w.data.data(), w.n, w.t);
    ASSERT_TRUE(a.ok() && b.ok());
    EXPECT_EQ(a->codes, b->codes);
    EXPECT_EQ(
        std::memcmp(a->times.data(), b->times.data(), a->times.size() * 4), 0);
    EXPECT_EQ(std::memcmp(a->latents.data(), b->latents.data(),
                          a->latents.size() * 4),
              0);
    const auto ra = model->Reconstruct(w.data.data(), w.n, w.t);
    const auto rb = (*loaded)->Reconstruct(w.data.data(), w.n, w.t);
    ASSERT_TRUE(ra.ok() && rb.ok());
    EXPECT_EQ(std::memcmp(ra->data(), rb->data(), ra->size() * 4), 0);
    EXPECT_EQ(model->ToBytes(), (*loaded)->ToBytes());
  }
}

TEST(KeyframeModelTest, CorruptForeignOldAndTruncatedFilesAreRefused) {
  const Windows w = LoadWindows(60, 8);
  ModelConfig relative =
      SmallConfig(EncoderVariant::kTransformerVq, Spacing::kLearned);
  relative.trajectory = Trajectory::kRelative;
  auto model = MakeModel(relative, w);
  const std::string good = model->ToBytes();
  auto refused = [](const std::string& bytes,
                    const std::string& why) -> std::string {
    auto m = KeyframeModel::FromBytes(bytes, "m.mkf");
    if (m.ok()) {
      ADD_FAILURE() << why << ": accepted";
      return "";
    }
    EXPECT_EQ(m.status().code(), StatusCode::kCorrupt) << why;
    EXPECT_NE(m.status().message().find("m.mkf: not a usable mocapdb model"),
              std::string::npos)
        << m.status().message();
    return m.status().message();
  };
  EXPECT_NE(refused("", "empty").find("magic"), std::string::npos);
  EXPECT_NE(
      refused("\x89PNG\r\n\x1a\n" + std::string(100, 'x'), "png").find("magic"),
      std::string::npos);
  EXPECT_NE(
      refused(good.substr(0, good.size() / 2), "truncated").find("checksum"),
      std::string::npos);
  for (std::size_t at : {std::size_t{20}, good.size() / 3, good.size() - 9}) {
    std::string flipped = good;
    flipped[at] ^= 0x20;
    EXPECT_NE(refused(flipped, "flipped").find("checksum"), std::string::npos)
        << at;
  }
  // Another format version with a valid checksum: a future one, and a
  // version 1 model (one skeleton's rotations), which says to retrain.
  const auto with_version = [&](char v) {
    std::string other = good.substr(0, good.size() - 8);
    other[8] = v;
    const std::uint64_t sum = XXH64_for_test(other);
    other.append(reinterpret_cast<const char*>(&sum), 8);
    return other;
  };
  EXPECT_NE(refused(with_version(4), "version").find("format version 4"),
            std::string::npos);
  // Format 2 models predate relative paths: read as absolute ones.
  auto v2 = KeyframeModel::FromBytes(with_version(2), "m.mkf");
  ASSERT_TRUE(v2.ok()) << v2.status().message();
  EXPECT_EQ((*v2)->config().trajectory, Trajectory::kAbsolute);
  EXPECT_EQ(model->config().trajectory, Trajectory::kRelative);
  const std::string old = refused(with_version(1), "version 1");
  EXPECT_NE(old.find("train a new model"), std::string::npos) << old;
  Result<std::unique_ptr<KeyframeModel>> missing =
      KeyframeModel::Load("/nonexistent/m.mkf");
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), StatusCode::kIoError);
}

}  // namespace
}  // namespace mocapdb
