#include "indexer/eval_plots.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "engine/plot/canvas.h"

namespace mocapdb {
namespace {

constexpr Rgb kTruthInk{0.1, 0.1, 0.1}, kModelInk{0.85, 0.33, 0.1},
    kUniformInk{0.0, 0.45, 0.74}, kKeyInk{0.47, 0.67, 0.19};

// Normalised histogram as a step curve on log10 (empty bins at the floor).
void HistogramCurve(const std::vector<double>& counts, double hi, double floor,
                    std::vector<double>* xs, std::vector<double>* ys) {
  double total = 0;
  for (double c : counts) total += c;
  const double width = hi / counts.size();
  for (std::size_t i = 0; i < counts.size(); ++i) {
    const double v = counts[i] > 0 ? std::log10(counts[i] / total) : floor;
    xs->push_back(i * width);
    ys->push_back(std::max(v, floor));
    xs->push_back((i + 1) * width);
    ys->push_back(std::max(v, floor));
  }
}

}  // namespace

Result<std::vector<std::string>> WriteEvalPlots(const EvalReport& r,
                                                const std::string& model_name,
                                                const std::string& dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) return IoError(dir + ": " + ec.message());
  const EvalReport::PlotData& p = r.plots;
  if (p.truth_histogram.empty() || p.method_histograms.size() < 2) {
    return InvalidArgument("the evaluation has nothing to plot");
  }
  std::vector<std::string> written;
  const std::string unit = "units/s";
  {
    Canvas c(1000, 600);
    double total = 0, smallest = 1;
    for (double v : p.truth_histogram) total += v;
    for (double v : p.truth_histogram)
      if (v > 0) smallest = std::min(smallest, v / total);
    const double floor = std::floor(std::log10(smallest)) - 1;
    c.Frame(90, 60, 960, 520, 0, p.speed_hi, floor, 0);
    c.Axes(8, 0, true, "extremity joint speed (" + unit + ")",
           "share of frames (log scale)");
    std::vector<double> xs, ys;
    HistogramCurve(p.truth_histogram, p.speed_hi, floor, &xs, &ys);
    c.Polyline(xs, ys, kTruthInk, 2.5);
    xs.clear(), ys.clear();
    HistogramCurve(p.method_histograms[1], p.speed_hi, floor, &xs, &ys);
    c.Polyline(xs, ys, kUniformInk, 2, true);
    xs.clear(), ys.clear();
    HistogramCurve(p.method_histograms[0], p.speed_hi, floor, &xs, &ys);
    c.Polyline(xs, ys, kModelInk, 2);
    c.Color({0, 0, 0});
    c.Text(500, 32,
           "Speed histograms, " + std::to_string(r.windows) + " " + r.split +
               " windows (" + model_name + ")",
           17, 0.5, true);
    char a[96], b[96];
    std::snprintf(a, sizeof a, "model reconstruction, KL %.3f",
                  r.methods[0].kl_velocity);
    std::snprintf(b, sizeof b, "uniform subsampling (regular spacing), KL %.3f",
                  r.methods[1].kl_velocity);
    c.Legend(560, 90, {{kTruthInk, "ground truth"}, {kModelInk, a}, {kUniformInk, b}},
             {false, false, true});
    const std::string path = dir + "/speed_histograms.png";
    if (Status s = c.Write(path); !s.ok()) return s;
    written.push_back(path);
  }
  if (!p.hand_truth.empty()) {
    Canvas c(1000, 700);
    const double seconds = (r.frames - 1) / r.fps;
    double top = 1;
    for (const auto* v :
         {&p.hand_truth, &p.heel_truth, &p.hand_model, &p.heel_model})
      for (double x : *v) top = std::max(top, x);
    top *= 1.05;
    const auto panel =
        [&](double y0, double y1, const std::vector<double>& truth,
            const std::vector<double>& model, const std::string& joint) {
          c.Frame(90, y0, 960, y1, 0, seconds, 0, top);
          c.Axes(8, 4, false, "time in the window (s)",
                 joint + " speed (" + unit + ")");
          for (float t : p.model_times) {
            c.Color(kKeyInk);
            c.Line(c.X(t * seconds), y0, c.X(t * seconds), y1, 1.5);
          }
          std::vector<double> xs;
          for (std::size_t i = 0; i < truth.size(); ++i)
            xs.push_back((i + 0.5) / r.fps);
          c.Polyline(xs, truth, kTruthInk, 2.5);
          c.Polyline(xs, model, kModelInk, 2, true);
        };
    panel(70, 300, p.hand_truth, p.hand_model, p.hand);
    panel(390, 620, p.heel_truth, p.heel_model, p.heel);
    c.Color({0, 0, 0});
    c.Text(500, 40,
           "Hand and heel speed, window " + std::to_string(p.window) +
               ", with the model's " + std::to_string(r.keyframes) +
               " key-frame times",
           17, 0.5, true);
    c.Legend(700, 95,
             {{kTruthInk, "ground truth"},
              {kModelInk, "reconstruction"},
              {kKeyInk, "key-frame"}},
             {false, true, false});
    const std::string path = dir + "/keyframe_speeds.png";
    if (Status s = c.Write(path); !s.ok()) return s;
    written.push_back(path);
  }
  return written;
}

}  // namespace mocapdb
