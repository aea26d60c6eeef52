#include "indexer/train.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <nlohmann/json.hpp>

#include "tests/test_data.h"

namespace mocapdb {
namespace {

TrainOptions SmallRun(const std::string& out) {
  TrainOptions o;
  const auto files = ::mocapdb::testing::BandaiFiles();
  for (std::size_t i = 0; i < files.size(); i += 12)
    o.data_paths.push_back(files[i]);
  o.out = out;
  o.config.window.window_s = 2;
  o.config.codebook_size = 64;
  o.config.batch_size = 16;
  o.config.train_stride_s = 0.5;
  o.config.position_loss_weight = 1.0;  // as calibrated in model_test.cc
  o.epochs = 2;
  o.threads = 1;
  o.progress = false;
  o.log_epochs = false;
  return o;
}

std::string Bytes(const std::string& path) {
  Result<std::unique_ptr<KeyframeModel>> m = KeyframeModel::Load(path);
  EXPECT_TRUE(m.ok()) << m.status().message();
  return m.ok() ? (*m)->ToBytes() : "";
}

TEST(TrainTest, TrainsSplitsAndWritesALoadableModel) {
  const std::string out = ::mocapdb::testing::WriteTempFile("train_a.mkf", "");
  Result<TrainReport> r = TrainModel(SmallRun(out));
  ASSERT_TRUE(r.ok()) << r.status().message();
  EXPECT_EQ(r->files, 15);
  EXPECT_EQ(r->failed_files, 0);
  EXPECT_EQ(r->split_by, "take");
  EXPECT_EQ(r->train_takes + r->test_takes + r->too_short, 15);
  EXPECT_GE(r->test_takes, 1);
  EXPECT_GT(r->train_windows, 30);
  EXPECT_EQ(r->epochs, 2);
  EXPECT_GT(r->usage.used, 8);
  EXPECT_LT(r->validation.recon, 1.5);
  Result<std::unique_ptr<KeyframeModel>> m = KeyframeModel::Load(out);
  ASSERT_TRUE(m.ok()) << m.status().message();
  const auto stats = nlohmann::json::parse((*m)->training_stats());
  EXPECT_EQ(stats["epochs"], 2);
  EXPECT_EQ(stats["train_takes"], r->train_takes);
  EXPECT_TRUE(std::filesystem::exists(out + ".ckpt"));
}

TEST(TrainTest, SameSeedOnOneThreadGivesTheSameModel) {
  const std::string a =
      ::mocapdb::testing::WriteTempFile("train_seed_a.mkf", "");
  const std::string b =
      ::mocapdb::testing::WriteTempFile("train_seed_b.mkf", "");
  TrainOptions oa = SmallRun(a), ob = SmallRun(b);
  oa.epochs = ob.epochs = 1;
  ASSERT_TRUE(TrainModel(oa).ok());
  ASSERT_TRUE(TrainModel(ob).ok());
  // Training stats hold wall-clock figures; the weights must match exactly.
  auto weights = [](const std::string& path) {
    std::string bytes = Bytes(path);
    const std::size_t len =
        *reinterpret_cast<const std::uint64_t*>(bytes.data() + 16);
    return bytes.substr(24 + len, bytes.size() - 24 - len - 8);
  };
  EXPECT_EQ(weights(a), weights(b));
  TrainOptions oc =
      SmallRun(::mocapdb::testing::WriteTempFile("train_seed_c.mkf", ""));
  oc.epochs = 1;
  oc.seed = 2;
  ASSERT_TRUE(TrainModel(oc).ok());
  EXPECT_NE(weights(a), weights(oc.out));
}

TEST(TrainTest, ResumeContinuesFromTheCheckpoint) {
  const std::string out =
      ::mocapdb::testing::WriteTempFile("train_resume.mkf", "");
  TrainOptions o = SmallRun(out);
  o.epochs = 1;
  ASSERT_TRUE(TrainModel(o).ok());
  o.epochs = 3;
  o.resume = true;
  Result<TrainReport> r = TrainModel(o);
  ASSERT_TRUE(r.ok()) << r.status().message();
  EXPECT_EQ(r->epochs, 3);
  // Without a checkpoint, --resume says what is missing.
  TrainOptions fresh =
      SmallRun(::mocapdb::testing::WriteTempFile("never.mkf", ""));
  std::filesystem::remove(fresh.out + ".ckpt");
  fresh.resume = true;
  Result<TrainReport> missing = TrainModel(fresh);
  ASSERT_FALSE(missing.ok());
  EXPECT_NE(missing.status().message().find("never.mkf.ckpt"),
            std::string::npos)
      << missing.status().message();
}

TEST(TrainTest, BadInputsAreReported) {
  TrainOptions o = SmallRun(::mocapdb::testing::WriteTempFile("bad.mkf", ""));
  o.data_paths.push_back(
      ::mocapdb::testing::WriteTempFile("broken.bvh", "HIERARCHY\nROOT"));
  o.epochs = 1;
  Result<TrainReport> r = TrainModel(o);
  ASSERT_TRUE(r.ok()) << r.status().message();
  EXPECT_EQ(r->failed_files, 1);
  ASSERT_EQ(r->problems.size(), 1u);
  EXPECT_NE(r->problems[0].find("broken.bvh:2:"), std::string::npos)
      << r->problems[0];
  // Nothing long enough to train on.
  TrainOptions tiny =
      SmallRun(::mocapdb::testing::WriteTempFile("tiny.mkf", ""));
  tiny.config.window.window_s = 30;
  Result<TrainReport> none = TrainModel(tiny);
  ASSERT_FALSE(none.ok());
  EXPECT_NE(none.status().message().find("need at least 2 takes"),
            std::string::npos);
  TrainOptions nodata = SmallRun("x.mkf");
  nodata.data_paths = {"/nonexistent/folder"};
  EXPECT_EQ(TrainModel(nodata).status().code(), StatusCode::kNotFound);
}

TEST(TrainTest, SubjectsComeFromCmuStyleNames) {
  EXPECT_EQ(SubjectFromPath("/data/cmu131/131_02.bvh"), "131");
  EXPECT_EQ(SubjectFromPath("dataset-1_walk_normal_001.bvh"), "");
}

}  // namespace
}  // namespace mocapdb
