#include "indexer/train.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <nlohmann/json.hpp>

#include "indexer/evaluate.h"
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
  ASSERT_EQ(r->history.size(), 2u);
  // Two short epochs already beat the untrained model. Measured
  // (2026-12-15): 3.05 before training, 2.33 after (a ratio of 0.76).
  std::printf("validation recon %.3f before training, %.3f after\n",
              r->initial_validation.recon, r->validation.recon);
  EXPECT_LT(r->validation.recon, 0.9 * r->initial_validation.recon);
  Result<std::unique_ptr<KeyframeModel>> m = KeyframeModel::Load(out);
  ASSERT_TRUE(m.ok()) << m.status().message();
  const auto stats = nlohmann::json::parse((*m)->training_stats());
  EXPECT_EQ(stats["epochs"], 2);
  EXPECT_EQ(stats["train_takes"], r->train_takes);
  // The report names the machine: a retrained model is only the same on it.
  EXPECT_EQ(stats["machine"], DescribeMachine());
  EXPECT_NE(r->machine.find(" cores"), std::string::npos) << r->machine;
  EXPECT_EQ(r->machine.find("unknown CPU"), std::string::npos) << r->machine;
  // An x86 Linux's cpuinfo gives the CPU's generation (two "AMD EPYC"s with
  // the same flags trained apart): "(family 26, model 2, stepping 1)".
  std::ifstream cpuinfo("/proc/cpuinfo");
  const std::string info((std::istreambuf_iterator<char>(cpuinfo)),
                         std::istreambuf_iterator<char>());
  if (info.find("cpu family") != std::string::npos) {
    EXPECT_NE(r->machine.find(" (family "), std::string::npos) << r->machine;
    EXPECT_EQ(r->machine.find(", model , "), std::string::npos) << r->machine;
  }
  EXPECT_TRUE(std::filesystem::exists(out + ".ckpt"));
}

// The codebook figures of each epoch come from every training take, not from
// the first ones in path order (before: with 2,048 windows taken in order,
// bandai1 alone when given beside bandai2).
TEST(TrainTest, CodebookFiguresAreMeasuredOverEveryTrainingTake) {
  TrainOptions o =
      SmallRun(::mocapdb::testing::WriteTempFile("train_usage.mkf", ""));
  o.data_paths.clear();
  const auto files = ::mocapdb::testing::BandaiFiles();
  for (std::size_t i = 0; i < files.size(); i += 4)
    o.data_paths.push_back(files[i]);
  o.config.train_stride_s = 1.0 / 30;  // one frame: over 2,048 windows
  o.epochs = 1;
  Result<TrainReport> r = TrainModel(o);
  ASSERT_TRUE(r.ok()) << r.status().message();
  std::printf("%d usage windows from %d of %d training takes (%lld windows)\n",
              r->usage_windows, r->usage_takes, r->train_takes,
              static_cast<long long>(r->train_windows));
  ASSERT_GT(r->train_windows, 2 * 2048);
  EXPECT_EQ(r->usage_windows, 2048);
  // Every training take of at least one full window (2 s; all of these).
  EXPECT_EQ(r->usage_takes, r->train_takes);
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

// A resumed model's code counts start empty, so its first dead-code restart
// waits a whole interval of steps after the resume. Before, it came at the
// next multiple of the global step, on a few steps' counts.
TEST(TrainTest, AResumedRunWaitsAWholeIntervalBeforeItsFirstRestart) {
  TrainOptions probe =
      SmallRun(::mocapdb::testing::WriteTempFile("restart_probe.mkf", ""));
  probe.epochs = 1;
  Result<TrainReport> p = TrainModel(probe);
  ASSERT_TRUE(p.ok()) << p.status().message();
  const std::int64_t per_epoch = p->steps;
  ASSERT_GE(per_epoch, 4);
  // One restart in the second epoch of a straight run, at 1.5 epochs' steps.
  // Every code below the mean use is restarted, so a restart restarts some.
  const auto with_interval = [&](const std::string& name) {
    TrainOptions o = SmallRun(::mocapdb::testing::WriteTempFile(name, ""));
    o.config.dead_code_restart_steps = static_cast<int>(per_epoch * 3 / 2);
    o.config.rare_code_share = 0.999;
    return o;
  };
  const auto restarted_in = [](const TrainReport& r, int epoch) {
    for (const EpochRecord& e : r.history)
      if (e.epoch == epoch) return e.codes_restarted;
    ADD_FAILURE() << "no record of epoch " << epoch;
    return -1;
  };
  TrainOptions straight = with_interval("restart_straight.mkf");
  straight.epochs = 2;
  Result<TrainReport> s = TrainModel(straight);
  ASSERT_TRUE(s.ok()) << s.status().message();
  EXPECT_GT(restarted_in(*s, 2), 0);
  TrainOptions resumed = with_interval("restart_resumed.mkf");
  resumed.epochs = 1;
  ASSERT_TRUE(TrainModel(resumed).ok());
  resumed.epochs = 2;
  resumed.resume = true;
  Result<TrainReport> r = TrainModel(resumed);
  ASSERT_TRUE(r.ok()) << r.status().message();
  // Epoch 2 has per_epoch steps after the resume: fewer than the interval.
  EXPECT_EQ(restarted_in(*r, 2), 0);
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
  tiny.config.window.min_window_s = 30;
  Result<TrainReport> none = TrainModel(tiny);
  ASSERT_FALSE(none.ok());
  EXPECT_NE(none.status().message().find("need at least 2 takes"),
            std::string::npos);
  TrainOptions nodata = SmallRun("x.mkf");
  nodata.data_paths = {"/nonexistent/folder"};
  EXPECT_EQ(TrainModel(nodata).status().code(), StatusCode::kNotFound);
}

double MinValidationRecon(const TrainReport& r) {
  double best = 1e300;
  for (const EpochRecord& e : r.history)
    best = std::min(best, e.validation.recon);
  return best;
}

double TestMpjpe(const KeyframeModel& model, const TrainOptions& o) {
  EvalOptions eo;
  eo.data_paths = o.data_paths;
  eo.seed = o.seed;
  eo.progress = false;
  Result<EvalReport> r = EvaluateModel(model, eo);
  EXPECT_TRUE(r.ok()) << r.status().message();
  return r.ok() ? r->methods[0].mpjpe : 0;
}

// A learning rate 1000x too high for five steps in the middle of training
// blows the model up. With the guard, training restores the last good state
// and carries on; without it, the damage stays, and only the best-epoch
// selection keeps the written model sane. Either way the file written is
// the epoch with the best validation reconstruction.
TEST(TrainTest, ForcedDivergenceIsRestoredAndTheBestEpochIsWritten) {
  const auto spike = [](std::int64_t step) {
    return step >= 70 && step < 75 ? 1000.0 : 1.0;
  };
  TrainOptions guarded =
      SmallRun(::mocapdb::testing::WriteTempFile("diverge_on.mkf", ""));
  guarded.epochs = 15;
  guarded.config.batch_size = 8;  // 8 steps an epoch
  guarded.lr_fault = spike;
  TrainOptions unguarded = guarded;
  unguarded.out = ::mocapdb::testing::WriteTempFile("diverge_off.mkf", "");
  unguarded.config.divergence_factor = 0;
  Result<TrainReport> on = TrainModel(guarded);
  ASSERT_TRUE(on.ok()) << on.status().message();
  Result<TrainReport> off = TrainModel(unguarded);
  ASSERT_TRUE(off.ok()) << off.status().message();
  ASSERT_GT(on->steps, 100);  // the spike lands mid-run, after 50 healthy steps

  EXPECT_GE(on->divergences, 1);
  EXPECT_EQ(off->divergences, 0);
  EXPECT_LT(on->lr_scale, 1.0);
  for (const TrainReport* r : {&*on, &*off}) {
    ASSERT_EQ(static_cast<int>(r->history.size()), 15);
    EXPECT_DOUBLE_EQ(r->validation.recon, MinValidationRecon(*r));
    EXPECT_DOUBLE_EQ(r->history[r->best_epoch - 1].validation.recon,
                     r->validation.recon);
  }
  // Measured (2026-12-15, seed 1): guarded last/best validation recon 1.05
  // (3 restores), unguarded 6.7e5 (the damage is never trained away). The
  // bound of 2 sits far from both.
  EXPECT_LT(on->last.validation.recon, 2.0 * on->validation.recon);
  EXPECT_GT(off->last.validation.recon, 2.0 * off->validation.recon);

  // The written file is the best epoch, not the last: its test MPJPE beats
  // the last epoch's checkpoint in the unguarded run.
  Result<std::unique_ptr<KeyframeModel>> written =
      KeyframeModel::Load(unguarded.out);
  Result<std::unique_ptr<KeyframeModel>> last =
      KeyframeModel::Load(unguarded.out + ".ckpt");
  ASSERT_TRUE(written.ok() && last.ok());
  const auto stats = nlohmann::json::parse((*written)->training_stats());
  EXPECT_EQ(stats["best_epoch"], off->best_epoch);
  EXPECT_EQ(stats["last_epoch"]["epoch"], 15);
  EXPECT_LT(TestMpjpe(**written, unguarded), TestMpjpe(**last, unguarded));
}

TEST(TrainTest, ANonFiniteLossIsRestored) {
  TrainOptions o = SmallRun(::mocapdb::testing::WriteTempFile("nan.mkf", ""));
  o.epochs = 12;
  o.config.batch_size = 8;
  o.lr_fault = [](std::int64_t step) {
    return step == 70 ? std::numeric_limits<double>::quiet_NaN() : 1.0;
  };
  Result<TrainReport> r = TrainModel(o);
  ASSERT_TRUE(r.ok()) << r.status().message();
  EXPECT_EQ(r->divergences, 1);
  EXPECT_TRUE(std::isfinite(r->last.validation.recon));
  EXPECT_TRUE(std::isfinite(r->last.train.total));
}

// EvaluateModel's stages on their own: the takes as training reads them
// (a broken file reported, not fatal), and the windows of the test split,
// each the rows ExtractWindow gives at its take and start.
TEST(EvalStages, ReadAndCutAsTrainingSplits) {
  EvalOptions eo;
  const auto files = ::mocapdb::testing::BandaiFiles();
  for (std::size_t i = 0; i < files.size(); i += 20)
    eo.data_paths.push_back(files[i]);
  eo.data_paths.push_back(
      ::mocapdb::testing::WriteTempFile("eval_broken.bvh", "HIERARCHY\nROOT"));
  ModelConfig config;
  config.window.window_s = 2;
  EvalReport report;
  report.frames = config.window.frames();
  Result<std::vector<EvalTake>> takes = ReadEvalTakes(config, eo, &report);
  ASSERT_TRUE(takes.ok()) << takes.status().message();
  const int readable = static_cast<int>(eo.data_paths.size()) - 1;
  EXPECT_EQ(static_cast<int>(takes->size()) + report.skipped_takes,
            readable + 1);
  ASSERT_EQ(report.problems.size(), 1u);
  EXPECT_NE(report.problems[0].find("eval_broken.bvh:2:"), std::string::npos);
  Result<EvalWindows> w = CutEvalWindows(*takes, config, eo, &report);
  ASSERT_TRUE(w.ok()) << w.status().message();
  std::vector<std::string> names, subjects;
  for (const EvalTake& t : *takes) {
    names.push_back(t.name);
    subjects.push_back(t.subject);
  }
  std::string split_by;
  const std::vector<bool> test =
      SplitTestTakes(names, subjects, eo.seed, eo.test_fraction, &split_by);
  EXPECT_EQ(report.split_by, split_by);
  int expected = 0;
  for (std::size_t i = 0; i < takes->size(); ++i) {
    if (test[i])
      expected += static_cast<int>(
          WindowStarts(
              (*takes)[i].prepared.num_frames, report.frames,
              static_cast<int>(std::lround(eo.stride_s * config.window.fps)))
              .size());
  }
  EXPECT_GT(expected, 0);
  EXPECT_EQ(w->size(), expected);
  EXPECT_EQ(report.windows, expected);
  std::vector<float> rows(static_cast<std::size_t>(w->frames) * kFeatureDim);
  for (int i = 0; i < w->size(); i += 7) {
    ExtractWindow(w->where[i].take->prepared, w->where[i].start, w->frames,
                  rows.data());
    EXPECT_TRUE(std::equal(rows.begin(), rows.end(), w->window(i))) << i;
  }
}

TEST(TrainStages, TheSummaryLineGivesTheBestAndLastEpochs) {
  TrainReport r;
  r.epochs = 3;
  r.best_epoch = 2;
  r.validation.recon = 0.5;
  r.usage = {40, 64, 30.3};
  r.last.validation.recon = 0.625;
  r.last.usage = {38, 64, 29};
  r.steps = 120;
  r.seconds = 61.4;
  r.windows_per_s = 250;
  EXPECT_EQ(TrainSummaryText(r, "m.mkf"),
            "wrote m.mkf: the best of 3 epochs, epoch 2: validation recon "
            "0.5000, codes used 40/64 (perplexity 30.3); last epoch: "
            "validation recon 0.6250, codes used 38; 120 steps in 61 s (250 "
            "windows/s)");
  r.divergences = 1;
  r.lr_scale = 0.5;
  EXPECT_NE(TrainSummaryText(r, "m.mkf")
                .find("; 1 divergence(s) restored (learning rate x0.5)"),
            std::string::npos);
}

TEST(TrainTest, SubjectsComeFromCmuStyleNames) {
  EXPECT_EQ(SubjectFromPath("/data/cmu131/131_02.bvh"), "131");
  EXPECT_EQ(SubjectFromPath("dataset-1_walk_normal_001.bvh"), "");
}

}  // namespace
}  // namespace mocapdb
