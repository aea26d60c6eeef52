#include <gtest/gtest.h>
#include <xxhash.h>

#include <cstring>
#include <random>

#include "engine/model/interpolation.h"
#include "engine/model/keyframe_model.h"
#include "engine/model/torch_net.h"
#include "engine/motion/analysis.h"
#include "engine/motion/bvh_reader.h"
#include "engine/motion/motion_ops.h"
#include "tests/test_data.h"

namespace mocapdb {
namespace {

std::uint64_t XXH64_for_test(const std::string& s) {
  return XXH64(s.data(), s.size(), 0);
}

using model_internal::InterpolateBatch;
using model_internal::KeyframeNet;

// A small but complete configuration: 2 s windows at 30 fps, 4 kf/s.
ModelConfig SmallConfig(EncoderVariant v, Spacing s) {
  ModelConfig c;
  c.variant = v;
  c.spacing = s;
  c.window.fps = 30;
  c.window.window_s = 2;
  c.window.keyframes_per_s = 4;
  c.codebook_size = 128;
  // The thresholds below were measured with equal weight on the rotation and
  // position groups; the default (4) trades them for a better trajectory.
  c.position_loss_weight = 1.0;
  return c;
}

struct Windows {
  FeatureLayout layout;
  std::string signature;
  Skeleton skeleton;
  std::vector<float> data;  // n x T x D
  int n = 0;
};

// n windows of T frames cut from Bandai takes (every 7th take, stride 20).
Windows LoadWindows(int t, int n) {
  Windows w;
  const auto files = ::mocapdb::testing::BandaiFiles();
  for (std::size_t i = 0; i < files.size() && w.n < n; i += 7) {
    Result<Motion> m = ReadBvhFile(files[i]);
    EXPECT_TRUE(m.ok());
    if (w.n == 0) {
      w.layout.num_joints = m->num_joints();
      w.layout.reference_joint = FindReferenceJoint(m->skeleton);
      w.layout.up = DetectUpAxis(*m).up;
      w.signature = SkeletonSignature(m->skeleton);
      w.skeleton = m->skeleton;
    }
    const PreparedTake take = PrepareTake(*m, w.layout);
    for (int start : WindowStarts(m->num_frames, t, 20)) {
      if (w.n == n) break;
      w.data.resize(static_cast<std::size_t>(w.n + 1) * t * w.layout.dim());
      ExtractWindow(
          take, start, t,
          &w.data[static_cast<std::size_t>(w.n) * t * w.layout.dim()]);
      ++w.n;
    }
  }
  return w;
}

std::unique_ptr<KeyframeModel> MakeModel(const ModelConfig& c, const Windows& w,
                                         std::uint64_t seed = 1) {
  const FeatureStats stats = ComputeFeatureStats(
      w.data.data(), static_cast<std::int64_t>(w.n) * c.window.frames(),
      w.layout.dim());
  auto m = KeyframeModel::Create(c, w.layout, w.signature, stats, seed);
  EXPECT_TRUE(m.ok()) << m.status().message();
  return std::move(m).value();
}

TEST(KeyframeTimesTest, LearnedTimesStartAtZeroEndAtOneAndIncrease) {
  const ModelConfig c =
      SmallConfig(EncoderVariant::kTransformerVq, Spacing::kLearned);
  KeyframeNet net(c, 21);
  torch::manual_seed(3);
  const torch::Tensor logits = 5 * torch::randn({64, c.window.keyframes() - 1});
  const torch::Tensor t = net->Times(logits);
  ASSERT_EQ(t.size(1), c.window.keyframes());
  EXPECT_EQ(t.select(1, 0).abs().max().item<float>(), 0.0f);
  EXPECT_EQ((t.select(1, -1) - 1).abs().max().item<float>(), 0.0f);
  const torch::Tensor steps =
      t.narrow(1, 1, t.size(1) - 1) - t.narrow(1, 0, t.size(1) - 1);
  EXPECT_GT(steps.min().item<float>(), 0.0f);
}

TEST(KeyframeTimesTest, UniformSpacingIsExact) {
  const ModelConfig c =
      SmallConfig(EncoderVariant::kTransformerVq, Spacing::kUniform);
  KeyframeNet net(c, 21);
  const torch::Tensor t =
      net->Times(torch::randn({4, c.window.keyframes() - 1}));
  const auto want = UniformKeyframeTimes(c.window.keyframes());
  for (int i = 0; i < c.window.keyframes(); ++i) {
    EXPECT_NEAR(t[2][i].item<float>(), want[i], 1e-7);
  }
}

// Random valid key poses: 6D of random rotations, positions in cm.
std::vector<float> RandomKeyPoses(const FeatureLayout& l, int kf,
                                  std::mt19937& rng) {
  std::normal_distribution<double> n(0, 1);
  std::vector<float> poses(static_cast<std::size_t>(kf) * l.dim());
  for (int i = 0; i < kf; ++i) {
    for (int j = 0; j < l.num_joints; ++j) {
      const Eigen::Matrix3d r =
          Eigen::Quaterniond(
              Eigen::Vector4d(n(rng), n(rng), n(rng), n(rng)).normalized())
              .toRotationMatrix();
      for (int k = 0; k < 3; ++k) {
        poses[i * l.dim() + 6 * j + k] = static_cast<float>(r(k, 0));
        poses[i * l.dim() + 6 * j + 3 + k] = static_cast<float>(r(k, 1));
      }
    }
    for (int k = 0; k < 3; ++k)
      poses[i * l.dim() + l.position_offset() + k] = 50 * n(rng);
  }
  return poses;
}

TEST(InterpolationTest, KeyPosesComeBackAtKeyFrameTimes) {
  FeatureLayout l;
  l.num_joints = 5;
  std::mt19937 rng(1);
  const int kf = 5, t = 41;  // frame n sits at n / 40
  const std::vector<float> poses = RandomKeyPoses(l, kf, rng);
  const std::vector<float> times = {0.0f, 3 / 40.0f, 20 / 40.0f, 22 / 40.0f,
                                    1.0f};
  std::vector<float> eigen_out(static_cast<std::size_t>(t) * l.dim());
  InterpolateKeyframes(l, poses.data(), times.data(), kf, t, eigen_out.data());
  const torch::Tensor torch_out =
      InterpolateBatch(l, torch::tensor(poses).view({1, kf, l.dim()}),
                       torch::tensor(times).view({1, kf}), t)
          .contiguous();
  const int frame_of[] = {0, 3, 20, 22, 40};
  for (int i = 0; i < kf; ++i) {
    for (int d = 0; d < l.dim(); ++d) {
      const float want = poses[i * l.dim() + d];
      ASSERT_NEAR(eigen_out[frame_of[i] * l.dim() + d], want,
                  2e-5 * (1 + std::abs(want)))
          << "key " << i << " channel " << d;
      ASSERT_NEAR(torch_out[0][frame_of[i]][d].item<float>(), want,
                  2e-5 * (1 + std::abs(want)));
    }
  }
}

TEST(InterpolationTest, TorchAgreesWithEigen) {
  FeatureLayout l;
  l.num_joints = 22;
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(0.05f, 1.0f);
  const int kf = 16, t = 120, batch = 8;
  std::vector<float> poses, times;
  for (int b = 0; b < batch; ++b) {
    auto p = RandomKeyPoses(l, kf, rng);
    poses.insert(poses.end(), p.begin(), p.end());
    std::vector<float> gaps(kf - 1);
    float sum = 0;
    for (float& g : gaps) sum += (g = u(rng));
    float acc = 0;
    times.push_back(0);
    for (int i = 0; i < kf - 2; ++i) times.push_back(acc += gaps[i] / sum);
    times.push_back(1);
  }
  const torch::Tensor out =
      InterpolateBatch(l, torch::tensor(poses).view({batch, kf, l.dim()}),
                       torch::tensor(times).view({batch, kf}), t)
          .contiguous();
  const float* tp = out.data_ptr<float>();
  double worst = 0;
  for (int b = 0; b < batch; ++b) {
    std::vector<float> e(static_cast<std::size_t>(t) * l.dim());
    InterpolateKeyframes(l, &poses[b * kf * l.dim()], &times[b * kf], kf, t,
                         e.data());
    for (int i = 0; i < t * l.dim(); ++i) {
      const double scale = i % l.dim() >= l.position_offset() ? 100.0 : 1.0;
      worst = std::max(worst, std::abs(e[i] - tp[b * t * l.dim() + i]) / scale);
    }
  }
  EXPECT_LT(worst, 1e-5);
}

TEST(KeyframeNetTest, GradientsReachEncoderThroughQuantizerAndTimeLogits) {
  const Windows w = LoadWindows(60, 8);
  ASSERT_EQ(w.n, 8);
  for (EncoderVariant v :
       {EncoderVariant::kTransformerVq, EncoderVariant::kCnnVq}) {
    const ModelConfig c = SmallConfig(v, Spacing::kLearned);
    torch::manual_seed(1);
    KeyframeNet net(c, w.layout.dim());
    const torch::Tensor x = torch::randn({8, 60, w.layout.dim()});
    auto out = model_internal::RunForward(net, w.layout, x);
    model_internal::TotalLoss(out, c, 0.0).backward();
    const torch::Tensor enc_grad =
        c.is_transformer() ? net->embed->weight.grad()
                           : net->cnn_encoder->parameters().front().grad();
    ASSERT_TRUE(enc_grad.defined());
    EXPECT_GT(enc_grad.abs().sum().item<double>(), 0) << VariantName(v);
    // The time-logit channel is the last output row of the decoder.
    const torch::Tensor time_grad =
        net->dec2->weight.grad().select(0, w.layout.dim());
    EXPECT_GT(time_grad.abs().sum().item<double>(), 0) << VariantName(v);
    EXPECT_GT(net->codebook.grad().abs().sum().item<double>(), 0);
  }
}

// Reconstruction loss (rotation MSE + position MSE, normalised) after 400
// steps, from ~1.98 at the start. Measured: transformer VQ/AE 0.036-0.048;
// the 1D-CNN baseline fits the hips trajectory more slowly, 0.127-0.236.
constexpr double kOverfitLossTransformer = 0.1;
constexpr double kOverfitLossCnn = 0.35;

// Each variant must fit 8 real windows (normalised MSE starts near 1).
TEST(KeyframeModelTest, EveryVariantOverfitsEightWindows) {
  SetModelThreads(2);
  const Windows w = LoadWindows(60, 8);
  for (EncoderVariant v :
       {EncoderVariant::kTransformerVq, EncoderVariant::kTransformerAe,
        EncoderVariant::kCnnVq}) {
    for (Spacing s : {Spacing::kLearned, Spacing::kUniform}) {
      ModelConfig c = SmallConfig(v, s);
      c.learning_rate = 3e-3;
      auto model = MakeModel(c, w);
      const double first = model->Evaluate(w.data.data(), w.n)->recon;
      double last = first;
      for (int step = 0; step < 400; ++step) {
        ASSERT_TRUE(model->TrainStep(w.data.data(), w.n, 0.0).ok());
        if (step % 50 == 49 && c.uses_vq()) {
          ASSERT_TRUE(model->RestartDeadCodes(w.data.data(), w.n).ok());
        }
      }
      last = model->Evaluate(w.data.data(), w.n)->recon;
      std::printf("%s/%s: recon %.4f -> %.4f after 400 steps\n",
                  VariantName(v).c_str(), SpacingName(s).c_str(), first, last);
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
  auto mean_entropy = [&](KeyframeModel& m) {
    return m.Evaluate(w.data.data(), w.n)->entropy;
  };
  auto without = MakeModel(c, w, 5);
  auto with = MakeModel(c, w, 5);
  for (int step = 0; step < 150; ++step) {
    ASSERT_TRUE(without->TrainStep(w.data.data(), w.n, 0.0).ok());
    ASSERT_TRUE(with->TrainStep(w.data.data(), w.n, 1.0).ok());
  }
  const double h0 = mean_entropy(*without), h1 = mean_entropy(*with);
  const double uniform = std::log(kf - 1.0);
  std::printf(
      "spacing entropy: lambda 0 -> %.4f, lambda 1 -> %.4f (uniform %.4f)\n",
      h0, h1, uniform);
  EXPECT_GT(h1, h0);
  EXPECT_GT(h1, 0.995 * uniform);
  // The times themselves end up nearly uniform.
  Result<KeyframeEncoding> e = with->Encode(w.data.data(), w.n);
  ASSERT_TRUE(e.ok());
  const auto want = UniformKeyframeTimes(kf);
  for (int i = 0; i < kf; ++i) EXPECT_NEAR(e->times[i], want[i], 0.02);
}

TEST(KeyframeModelTest, SaveLoadGivesBitIdenticalOutputs) {
  const Windows w = LoadWindows(60, 8);
  for (EncoderVariant v :
       {EncoderVariant::kTransformerVq, EncoderVariant::kCnnVq,
        EncoderVariant::kTransformerAe}) {
    const ModelConfig c = SmallConfig(v, Spacing::kLearned);
    auto model = MakeModel(c, w);
    for (int i = 0; i < 5; ++i)
      ASSERT_TRUE(model->TrainStep(w.data.data(), w.n, 0.1).ok());
    model->set_training_stats(R"({"epochs": 1})");
    const std::string path = ::mocapdb::testing::WriteTempFile("model.mkf", "");
    ASSERT_TRUE(model->Save(path).ok());
    Result<std::unique_ptr<KeyframeModel>> loaded = KeyframeModel::Load(path);
    ASSERT_TRUE(loaded.ok()) << loaded.status().message();
    EXPECT_EQ((*loaded)->training_stats(), R"({"epochs":1})");
    EXPECT_EQ((*loaded)->skeleton_signature(), w.signature);
    const auto a = model->Encode(w.data.data(), w.n);
    const auto b = (*loaded)->Encode(w.data.data(), w.n);
    ASSERT_TRUE(a.ok() && b.ok());
    EXPECT_EQ(a->codes, b->codes);
    EXPECT_EQ(
        std::memcmp(a->times.data(), b->times.data(), a->times.size() * 4), 0);
    EXPECT_EQ(std::memcmp(a->latents.data(), b->latents.data(),
                          a->latents.size() * 4),
              0);
    const auto ra = model->Reconstruct(w.data.data(), w.n);
    const auto rb = (*loaded)->Reconstruct(w.data.data(), w.n);
    ASSERT_TRUE(ra.ok() && rb.ok());
    EXPECT_EQ(std::memcmp(ra->data(), rb->data(), ra->size() * 4), 0);
    EXPECT_EQ(model->ToBytes(), (*loaded)->ToBytes());
  }
}

TEST(KeyframeModelTest, CorruptForeignAndTruncatedFilesAreRefused) {
  const Windows w = LoadWindows(60, 8);
  auto model = MakeModel(
      SmallConfig(EncoderVariant::kTransformerVq, Spacing::kLearned), w);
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
  // A future format version with a valid checksum.
  std::string future = good.substr(0, good.size() - 8);
  future[8] = 2;
  const std::uint64_t sum = XXH64_for_test(future);
  future.append(reinterpret_cast<const char*>(&sum), 8);
  EXPECT_NE(refused(future, "version").find("format version 2"),
            std::string::npos);
  Result<std::unique_ptr<KeyframeModel>> missing =
      KeyframeModel::Load("/nonexistent/m.mkf");
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), StatusCode::kIoError);
}

TEST(KeyframeModelTest, MismatchedSkeletonIsAClearError) {
  const Windows w = LoadWindows(60, 8);
  auto model = MakeModel(
      SmallConfig(EncoderVariant::kTransformerVq, Spacing::kLearned), w);
  EXPECT_TRUE(model->CheckSkeleton(w.skeleton).ok());
  Result<Motion> cmu = ReadBvhFile(::mocapdb::testing::CmuFiles().at(0));
  ASSERT_TRUE(cmu.ok());
  const Status s = model->CheckSkeleton(cmu->skeleton);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("the take has 31 joints"), std::string::npos)
      << s.message();
  EXPECT_NE(s.message().find("trained on 22 joints"), std::string::npos)
      << s.message();
}

}  // namespace
}  // namespace mocapdb
