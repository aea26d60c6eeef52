#include "indexer/eval_plots.h"

#include <cairo.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>

namespace mocapdb {
namespace {

struct Rgb {
  double r, g, b;
};
constexpr Rgb kTruth{0.1, 0.1, 0.1}, kModel{0.85, 0.33, 0.1},
    kUniform{0.0, 0.45, 0.74}, kGrid{0.88, 0.88, 0.88}, kKey{0.47, 0.67, 0.19};

// 1, 2 or 5 times a power of ten, at least `raw`.
double NiceStep(double raw) {
  if (!(raw > 0)) return 1;
  const double p = std::pow(10.0, std::floor(std::log10(raw)));
  for (double m : {1.0, 2.0, 5.0, 10.0})
    if (m * p >= raw) return m * p;
  return 10 * p;
}

// A plot area in a PNG: data ranges mapped to pixels, axes, ticks, labels.
class Canvas {
 public:
  Canvas(int width, int height)
      : surface_(cairo_image_surface_create(CAIRO_FORMAT_RGB24, width, height)),
        cr_(cairo_create(surface_)),
        width_(width),
        height_(height) {
    cairo_set_source_rgb(cr_, 1, 1, 1);
    cairo_paint(cr_);
    cairo_select_font_face(cr_, "sans-serif", CAIRO_FONT_SLANT_NORMAL,
                           CAIRO_FONT_WEIGHT_NORMAL);
  }
  ~Canvas() {
    cairo_destroy(cr_);
    cairo_surface_destroy(surface_);
  }
  Canvas(const Canvas&) = delete;
  Canvas& operator=(const Canvas&) = delete;

  // The plot area in pixels and the data it shows (y may be log10).
  void Frame(double left, double top, double right, double bottom, double x0,
             double x1, double y0, double y1) {
    l_ = left, t_ = top, r_ = right, b_ = bottom;
    x0_ = x0, x1_ = x1, y0_ = y0, y1_ = y1;
  }
  double X(double x) const { return l_ + (x - x0_) / (x1_ - x0_) * (r_ - l_); }
  double Y(double y) const { return b_ - (y - y0_) / (y1_ - y0_) * (b_ - t_); }

  void Color(const Rgb& c) { cairo_set_source_rgb(cr_, c.r, c.g, c.b); }
  void Line(double x0, double y0, double x1, double y1, double width) {
    cairo_set_line_width(cr_, width);
    cairo_move_to(cr_, x0, y0);
    cairo_line_to(cr_, x1, y1);
    cairo_stroke(cr_);
  }
  void Polyline(const std::vector<double>& xs, const std::vector<double>& ys,
                const Rgb& c, double width, bool dashed = false) {
    if (xs.empty()) return;
    Color(c);
    cairo_set_line_width(cr_, width);
    const double dash[] = {6, 4};
    cairo_set_dash(cr_, dash, dashed ? 2 : 0, 0);
    cairo_move_to(cr_, X(xs[0]), Y(ys[0]));
    for (std::size_t i = 1; i < xs.size(); ++i)
      cairo_line_to(cr_, X(xs[i]), Y(ys[i]));
    cairo_stroke(cr_);
    cairo_set_dash(cr_, dash, 0, 0);
  }
  void Text(double x, double y, const std::string& s, double size,
            double align = 0, bool bold = false) {
    cairo_select_font_face(
        cr_, "sans-serif", CAIRO_FONT_SLANT_NORMAL,
        bold ? CAIRO_FONT_WEIGHT_BOLD : CAIRO_FONT_WEIGHT_NORMAL);
    cairo_set_font_size(cr_, size);
    cairo_text_extents_t e;
    cairo_text_extents(cr_, s.c_str(), &e);
    cairo_move_to(cr_, x - align * e.width, y);
    cairo_show_text(cr_, s.c_str());
  }
  void VerticalText(double x, double y, const std::string& s, double size) {
    cairo_save(cr_);
    cairo_translate(cr_, x, y);
    cairo_rotate(cr_, -M_PI / 2);
    Color({0, 0, 0});
    Text(0, 0, s, size, 0.5);
    cairo_restore(cr_);
  }
  // Grid lines and tick labels; log_y labels 10^k.
  void Axes(int x_ticks, int y_ticks, bool log_y, const std::string& x_label,
            const std::string& y_label) {
    const double xs = NiceStep((x1_ - x0_) / x_ticks);
    for (double x = std::ceil(x0_ / xs) * xs; x <= x1_ + 1e-9; x += xs) {
      Color(kGrid);
      Line(X(x), t_, X(x), b_, 1);
      char b[32];
      std::snprintf(b, sizeof b, "%g", x);
      Color({0.2, 0.2, 0.2});
      Text(X(x), b_ + 18, b, 12, 0.5);
    }
    const int lo = static_cast<int>(std::floor(y0_)),
              hi = static_cast<int>(std::ceil(y1_));
    const double ys = log_y ? 1 : NiceStep((y1_ - y0_) / y_ticks);
    const double first = log_y ? lo : std::ceil(y0_ / ys) * ys;
    for (double y = first; y <= (log_y ? hi : y1_) + 1e-9; y += ys) {
      if (y < y0_ - 1e-9 || y > y1_ + 1e-9) continue;
      Color(kGrid);
      Line(l_, Y(y), r_, Y(y), 1);
      char b[32];
      if (log_y) {
        std::snprintf(b, sizeof b, "1e%d", static_cast<int>(std::lround(y)));
      } else {
        std::snprintf(b, sizeof b, "%g", y);
      }
      Color({0.2, 0.2, 0.2});
      Text(l_ - 6, Y(y) + 4, b, 12, 1);
    }
    Color({0, 0, 0});
    cairo_set_line_width(cr_, 1.5);
    cairo_rectangle(cr_, l_, t_, r_ - l_, b_ - t_);
    cairo_stroke(cr_);
    Text((l_ + r_) / 2, b_ + 40, x_label, 14, 0.5);
    VerticalText(l_ - 52, (t_ + b_) / 2, y_label, 14);
  }
  void Legend(double x, double y,
              const std::vector<std::pair<Rgb, std::string>>& items,
              const std::vector<bool>& dashed = {}) {
    for (std::size_t i = 0; i < items.size(); ++i) {
      const double yy = y + 20 * i;
      Color(items[i].first);
      cairo_set_line_width(cr_, 2.5);
      const double dash[] = {6, 4};
      cairo_set_dash(cr_, dash, i < dashed.size() && dashed[i] ? 2 : 0, 0);
      cairo_move_to(cr_, x, yy - 4);
      cairo_line_to(cr_, x + 28, yy - 4);
      cairo_stroke(cr_);
      cairo_set_dash(cr_, dash, 0, 0);
      Color({0, 0, 0});
      Text(x + 36, yy, items[i].second, 13);
    }
  }
  cairo_t* cr() { return cr_; }
  Status Write(const std::string& path) {
    cairo_surface_flush(surface_);
    if (cairo_surface_write_to_png(surface_, path.c_str()) !=
        CAIRO_STATUS_SUCCESS)
      return IoError(path + ": could not write the PNG");
    return Status::Ok();
  }

 private:
  cairo_surface_t* surface_;
  cairo_t* cr_;
  int width_, height_;
  double l_ = 0, t_ = 0, r_ = 1, b_ = 1, x0_ = 0, x1_ = 1, y0_ = 0, y1_ = 1;
};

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
    c.Polyline(xs, ys, kTruth, 2.5);
    xs.clear(), ys.clear();
    HistogramCurve(p.method_histograms[1], p.speed_hi, floor, &xs, &ys);
    c.Polyline(xs, ys, kUniform, 2, true);
    xs.clear(), ys.clear();
    HistogramCurve(p.method_histograms[0], p.speed_hi, floor, &xs, &ys);
    c.Polyline(xs, ys, kModel, 2);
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
    c.Legend(560, 90, {{kTruth, "ground truth"}, {kModel, a}, {kUniform, b}},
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
            c.Color(kKey);
            c.Line(c.X(t * seconds), y0, c.X(t * seconds), y1, 1.5);
          }
          std::vector<double> xs;
          for (std::size_t i = 0; i < truth.size(); ++i)
            xs.push_back((i + 0.5) / r.fps);
          c.Polyline(xs, truth, kTruth, 2.5);
          c.Polyline(xs, model, kModel, 2, true);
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
             {{kTruth, "ground truth"},
              {kModel, "reconstruction"},
              {kKey, "key-frame"}},
             {false, true, false});
    const std::string path = dir + "/keyframe_speeds.png";
    if (Status s = c.Write(path); !s.ok()) return s;
    written.push_back(path);
  }
  return written;
}

}  // namespace mocapdb
