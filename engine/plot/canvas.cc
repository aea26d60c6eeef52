#include "engine/plot/canvas.h"

#include <cairo.h>

#include <cmath>
#include <cstdio>
#include <cstring>

namespace mocapdb {
namespace {
constexpr Rgb kGrid{0.88, 0.88, 0.88};
// A legend entry: the swatch line, the space before its label, and the
// space after it.
constexpr double kLegendSwatch = 28, kLegendLabelGap = 8, kLegendGap = 22;
}  // namespace

double NiceStep(double raw) {
  if (!(raw > 0)) return 1;
  const double p = std::pow(10.0, std::floor(std::log10(raw)));
  for (double m : {1.0, 2.0, 5.0, 10.0})
    if (m * p >= raw) return m * p;
  return 10 * p;
}

struct Canvas::Cairo {
  cairo_surface_t* surface;
  cairo_t* cr;
};

Canvas::Canvas(int width, int height)
    : cairo_(new Cairo), width_(width), height_(height) {
  cairo_->surface =
      cairo_image_surface_create(CAIRO_FORMAT_RGB24, width, height);
  cairo_->cr = cairo_create(cairo_->surface);
  cairo_t* cr = cairo_->cr;
  cairo_set_source_rgb(cr, 1, 1, 1);
  cairo_paint(cr);
  cairo_select_font_face(cr, "sans-serif", CAIRO_FONT_SLANT_NORMAL,
                         CAIRO_FONT_WEIGHT_NORMAL);
  cairo_set_line_cap(cr, CAIRO_LINE_CAP_ROUND);
  cairo_set_line_join(cr, CAIRO_LINE_JOIN_ROUND);
}

Canvas::~Canvas() {
  cairo_destroy(cairo_->cr);
  cairo_surface_destroy(cairo_->surface);
}

void Canvas::Color(const Rgb& c) {
  cairo_set_source_rgb(cairo_->cr, c.r, c.g, c.b);
}

void Canvas::Line(double x0, double y0, double x1, double y1, double width) {
  cairo_t* cr = cairo_->cr;
  cairo_set_line_width(cr, width);
  cairo_move_to(cr, x0, y0);
  cairo_line_to(cr, x1, y1);
  cairo_stroke(cr);
}

void Canvas::FillRect(double x, double y, double w, double h, const Rgb& c) {
  Color(c);
  cairo_rectangle(cairo_->cr, x, y, w, h);
  cairo_fill(cairo_->cr);
}

void Canvas::StrokeRect(double x, double y, double w, double h, const Rgb& c,
                        double width) {
  Color(c);
  cairo_set_line_width(cairo_->cr, width);
  cairo_rectangle(cairo_->cr, x, y, w, h);
  cairo_stroke(cairo_->cr);
}

void Canvas::FillCircle(double x, double y, double radius, const Rgb& c) {
  Color(c);
  cairo_new_path(cairo_->cr);
  cairo_arc(cairo_->cr, x, y, radius, 0, 2 * M_PI);
  cairo_fill(cairo_->cr);
}

void Canvas::Text(double x, double y, const std::string& s, double size,
                  double align, bool bold) {
  cairo_t* cr = cairo_->cr;
  cairo_select_font_face(
      cr, "sans-serif", CAIRO_FONT_SLANT_NORMAL,
      bold ? CAIRO_FONT_WEIGHT_BOLD : CAIRO_FONT_WEIGHT_NORMAL);
  cairo_set_font_size(cr, size);
  cairo_text_extents_t e;
  cairo_text_extents(cr, s.c_str(), &e);
  cairo_move_to(cr, x - align * e.x_advance, y);
  cairo_show_text(cr, s.c_str());
}

double Canvas::TextWidth(const std::string& s, double size, bool bold) {
  cairo_surface_t* surface =
      cairo_image_surface_create(CAIRO_FORMAT_RGB24, 1, 1);
  cairo_t* cr = cairo_create(surface);
  cairo_select_font_face(
      cr, "sans-serif", CAIRO_FONT_SLANT_NORMAL,
      bold ? CAIRO_FONT_WEIGHT_BOLD : CAIRO_FONT_WEIGHT_NORMAL);
  cairo_set_font_size(cr, size);
  cairo_text_extents_t e;
  cairo_text_extents(cr, s.c_str(), &e);
  cairo_destroy(cr);
  cairo_surface_destroy(surface);
  return e.x_advance;
}

std::vector<LegendBox> LayoutLegendRows(const std::vector<std::string>& labels,
                                        double size, double left, double right,
                                        double baseline, double row_height) {
  std::vector<LegendBox> boxes;
  std::vector<std::size_t> row;  // indices in the row being filled
  double row_width = 0, y = baseline;
  const auto close_row = [&] {
    double x = right - row_width;  // right-aligned
    for (std::size_t i : row) {
      boxes[i].x = x;
      boxes[i].y = y;
      x += boxes[i].width + kLegendGap;
    }
    row.clear();
    row_width = 0;
    y += row_height;
  };
  for (const std::string& label : labels) {
    LegendBox b;
    b.width = kLegendSwatch + kLegendLabelGap + Canvas::TextWidth(label, size);
    b.height = row_height;
    const double wider = row_width + (row.empty() ? 0 : kLegendGap) + b.width;
    if (!row.empty() && wider > right - left) close_row();
    row_width += (row.empty() ? 0 : kLegendGap) + b.width;
    row.push_back(boxes.size());
    boxes.push_back(b);
  }
  if (!row.empty()) close_row();
  return boxes;
}

void Canvas::Legend(const std::vector<LegendBox>& boxes,
                    const std::vector<std::pair<Rgb, std::string>>& items,
                    double size) {
  cairo_t* cr = cairo_->cr;
  for (std::size_t i = 0; i < items.size() && i < boxes.size(); ++i) {
    const LegendBox& b = boxes[i];
    Color(items[i].first);
    cairo_set_line_width(cr, 2.5);
    cairo_move_to(cr, b.x, b.y - 4);
    cairo_line_to(cr, b.x + kLegendSwatch, b.y - 4);
    cairo_stroke(cr);
    Color({0, 0, 0});
    Text(b.x + kLegendSwatch + kLegendLabelGap, b.y, items[i].second, size);
  }
}

void Canvas::VerticalText(double x, double y, const std::string& s,
                          double size) {
  cairo_t* cr = cairo_->cr;
  cairo_save(cr);
  cairo_translate(cr, x, y);
  cairo_rotate(cr, -M_PI / 2);
  Color({0, 0, 0});
  Text(0, 0, s, size, 0.5);
  cairo_restore(cr);
}

void Canvas::Polyline(const std::vector<double>& xs,
                      const std::vector<double>& ys, const Rgb& c, double width,
                      bool dashed) {
  if (xs.empty()) return;
  cairo_t* cr = cairo_->cr;
  Color(c);
  cairo_set_line_width(cr, width);
  const double dash[] = {6, 4};
  cairo_set_dash(cr, dash, dashed ? 2 : 0, 0);
  cairo_move_to(cr, X(xs[0]), Y(ys[0]));
  for (std::size_t i = 1; i < xs.size() && i < ys.size(); ++i)
    cairo_line_to(cr, X(xs[i]), Y(ys[i]));
  cairo_stroke(cr);
  cairo_set_dash(cr, dash, 0, 0);
}

void Canvas::Axes(int x_ticks, int y_ticks, bool log_y,
                  const std::string& x_label, const std::string& y_label) {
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
  StrokeRect(l_, t_, r_ - l_, b_ - t_, {0, 0, 0}, 1.5);
  Text((l_ + r_) / 2, b_ + 40, x_label, 14, 0.5);
  VerticalText(l_ - 52, (t_ + b_) / 2, y_label, 14);
}

void Canvas::Legend(double x, double y,
                    const std::vector<std::pair<Rgb, std::string>>& items,
                    const std::vector<bool>& dashed) {
  cairo_t* cr = cairo_->cr;
  for (std::size_t i = 0; i < items.size(); ++i) {
    const double yy = y + 20 * i;
    Color(items[i].first);
    cairo_set_line_width(cr, 2.5);
    const double dash[] = {6, 4};
    cairo_set_dash(cr, dash, i < dashed.size() && dashed[i] ? 2 : 0, 0);
    cairo_move_to(cr, x, yy - 4);
    cairo_line_to(cr, x + 28, yy - 4);
    cairo_stroke(cr);
    cairo_set_dash(cr, dash, 0, 0);
    Color({0, 0, 0});
    Text(x + 36, yy, items[i].second, 13);
  }
}

std::vector<std::uint32_t> Canvas::Pixels() {
  cairo_surface_flush(cairo_->surface);
  const unsigned char* data = cairo_image_surface_get_data(cairo_->surface);
  const int stride = cairo_image_surface_get_stride(cairo_->surface);
  std::vector<std::uint32_t> out(static_cast<std::size_t>(width_) * height_);
  for (int y = 0; y < height_; ++y)
    std::memcpy(&out[static_cast<std::size_t>(y) * width_],
                data + static_cast<std::size_t>(y) * stride,
                static_cast<std::size_t>(width_) * 4);
  return out;
}

Status Canvas::Write(const std::string& path) {
  cairo_surface_flush(cairo_->surface);
  if (cairo_surface_write_to_png(cairo_->surface, path.c_str()) !=
      CAIRO_STATUS_SUCCESS)
    return IoError(path + ": could not write the PNG");
  return Status::Ok();
}

}  // namespace mocapdb
