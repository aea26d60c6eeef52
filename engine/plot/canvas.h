// A PNG drawing surface on cairo for plots and contact sheets: a white
// canvas in pixels, with one "frame" at a time mapping a data range onto a
// rectangle of it. cairo stays in canvas.cc.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "engine/base/status.h"

namespace mocapdb {

struct Rgb {
  double r, g, b;
};

// 1, 2 or 5 times a power of ten, at least `raw`.
double NiceStep(double raw);

// One legend entry's place, in pixels: its swatch starts at x, its label's
// baseline is y; it covers [x, x + width) by [y - height + 4, y + 4).
struct LegendBox {
  double x = 0, y = 0, width = 0, height = 0;
  bool Overlaps(const LegendBox& o) const {
    return x < o.x + o.width && o.x < x + width && y - height < o.y &&
           o.y - o.height < y;
  }
};

// Legend entries laid out in rows between left and right, each row
// right-aligned, the first on `baseline` and each next one row_height below:
// an entry is its swatch, the label at `size` (measured with the canvas'
// font) and a gap, and goes to the next row when the row is full. Nothing
// overlaps; a label too long for a whole row is given the row.
std::vector<LegendBox> LayoutLegendRows(const std::vector<std::string>& labels,
                                        double size, double left, double right,
                                        double baseline, double row_height);

class Canvas {
 public:
  Canvas(int width, int height);  // white, RGB
  ~Canvas();
  Canvas(const Canvas&) = delete;
  Canvas& operator=(const Canvas&) = delete;

  int width() const { return width_; }
  int height() const { return height_; }

  // The plot area in pixels and the data it shows (y may be log10).
  void Frame(double left, double top, double right, double bottom, double x0,
             double x1, double y0, double y1) {
    l_ = left, t_ = top, r_ = right, b_ = bottom;
    x0_ = x0, x1_ = x1, y0_ = y0, y1_ = y1;
  }
  double X(double x) const { return l_ + (x - x0_) / (x1_ - x0_) * (r_ - l_); }
  double Y(double y) const { return b_ - (y - y0_) / (y1_ - y0_) * (b_ - t_); }

  // In pixels.
  void Color(const Rgb& c);
  void Line(double x0, double y0, double x1, double y1, double width);
  void FillRect(double x, double y, double w, double h, const Rgb& c);
  void StrokeRect(double x, double y, double w, double h, const Rgb& c,
                  double width);
  void FillCircle(double x, double y, double radius, const Rgb& c);
  // align: 0 left, 0.5 centred, 1 right of x; y is the baseline.
  void Text(double x, double y, const std::string& s, double size,
            double align = 0, bool bold = false);
  void VerticalText(double x, double y, const std::string& s, double size);
  // The advance of s in pixels, as Text draws it.
  static double TextWidth(const std::string& s, double size, bool bold = false);

  // In the frame's data coordinates.
  void Polyline(const std::vector<double>& xs, const std::vector<double>& ys,
                const Rgb& c, double width, bool dashed = false);
  // Grid lines and tick labels; log_y labels 10^k.
  void Axes(int x_ticks, int y_ticks, bool log_y, const std::string& x_label,
            const std::string& y_label);
  void Legend(double x, double y,
              const std::vector<std::pair<Rgb, std::string>>& items,
              const std::vector<bool>& dashed = {});
  // One entry per box (LayoutLegendRows), label at `size`.
  void Legend(const std::vector<LegendBox>& boxes,
              const std::vector<std::pair<Rgb, std::string>>& items,
              double size);

  // The pixels, 0xAARRGGBB per pixel row by row (alpha undefined).
  std::vector<std::uint32_t> Pixels();
  Status Write(const std::string& path);

 private:
  struct Cairo;
  std::unique_ptr<Cairo> cairo_;
  int width_, height_;
  double l_ = 0, t_ = 0, r_ = 1, b_ = 1, x0_ = 0, x1_ = 1, y0_ = 0, y1_ = 1;
};

}  // namespace mocapdb
