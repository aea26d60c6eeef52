// Pictures of a take's key-frame summary: the contact sheet (PNG, cairo) and
// the offline HTML page. Both use one orthographic camera per take.
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>

#include "engine/base/text.h"
#include "engine/motion/analysis.h"
#include "engine/motion/forward_kinematics.h"
#include "engine/motion/motion_ops.h"
#include "engine/plot/canvas.h"
#include "query/api_json.h"
#include "query/browse.h"
#include "query/player.h"
#include "query/web_assets.h"

namespace mocapdb {
namespace {

// The speed plot's place on the contact sheet, and its title.
constexpr double kContactSheetPlotLeft = 90, kContactSheetPlotRightMargin = 30;
constexpr const char* kContactSheetPlotTitle =
    "Hands and feet speed (ground truth)";

constexpr Rgb kLeft{0.0, 0.42, 0.74}, kRight{0.84, 0.30, 0.10},
    kCentre{0.22, 0.22, 0.22}, kKeyLine{0.47, 0.67, 0.19},
    kGround{0.55, 0.55, 0.55}, kFootL{0.30, 0.60, 0.90},
    kFootR{0.95, 0.55, 0.35};

using Side = BodySide;

// The first joint (not a finger or toe) whose name has any pattern, on a side.
int FindJoint(const Skeleton& s, const std::vector<Side>& sides, Side side,
              const std::vector<const char*>& patterns) {
  for (const char* p : patterns) {
    for (int j = 0; j < s.num_joints(); ++j) {
      const std::string n = AsciiLower(s.joints[j].name);
      if (sides[j] != side || n.find(p) == std::string::npos) continue;
      if (n.find("finger") != std::string::npos ||
          n.find("thumb") != std::string::npos ||
          n.find("index") != std::string::npos ||
          n.find("toe") != std::string::npos)
        continue;
      return j;
    }
  }
  return -1;
}

// Screen axes: x is the horizontal direction along which the limbs move
// most about the root over the key poses (each joint's mean offset from the
// root removed, so body width does not count): a walk is seen from the
// side, a wave from the front. y is up.
struct Camera {
  Eigen::Vector3d right, up;
  double floor = 0;  // lowest height of any joint over the take
  int centre = 0;    // figures are centred on this joint (the hips)
};

// The points the stick figures draw (bone ends): a marker root such as
// Bandai's joint_Root stays at the world origin while the body walks away,
// and counting it made the figures a fifth of their size.
std::vector<char> DrawnPoints(const std::vector<StickBone>& bones,
                              int points_per_frame) {
  std::vector<char> drawn(points_per_frame, 0);
  for (const StickBone& b : bones) drawn[b.from] = drawn[b.to] = 1;
  return drawn;
}

Camera ChooseCamera(const TakeSummary& s, const GlobalPositions& keys,
                    const GlobalPositions& truth,
                    const std::vector<char>& drawn) {
  Camera c;
  c.up = s.up.normalized();
  c.centre = std::max(FindReferenceJoint(s.truth.skeleton), 0);
  Eigen::Vector3d a = std::abs(c.up.x()) < 0.9 ? Eigen::Vector3d::UnitX()
                                               : Eigen::Vector3d::UnitZ();
  Eigen::Vector3d e1 = (a - c.up * c.up.dot(a)).normalized();
  Eigen::Vector3d e2 = c.up.cross(e1);
  const int np = keys.points_per_frame;
  std::vector<Eigen::Vector2d> mean(np, Eigen::Vector2d::Zero());
  auto offset = [&](int f, int j) {
    const Eigen::Vector3d d = keys.at(f, j) - keys.at(f, c.centre);
    return Eigen::Vector2d(d.dot(e1), d.dot(e2));
  };
  for (int f = 0; f < keys.num_frames; ++f)
    for (int j = 0; j < np; ++j) mean[j] += offset(f, j) / keys.num_frames;
  Eigen::Matrix2d cov = Eigen::Matrix2d::Identity() * 1e-9;
  for (int f = 0; f < keys.num_frames; ++f) {
    for (int j = 0; j < np; ++j) {
      if (!drawn[j]) continue;
      const Eigen::Vector2d h = offset(f, j) - mean[j];
      cov += h * h.transpose();
    }
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(cov);
  const Eigen::Vector2d v = eig.eigenvectors().col(1);  // largest
  c.right = (v.x() * e1 + v.y() * e2).normalized();
  c.floor = std::numeric_limits<double>::max();
  for (int f = 0; f < truth.num_frames; ++f)
    for (int j = 0; j < truth.points_per_frame; ++j)
      if (j < static_cast<int>(drawn.size()) && drawn[j])
        c.floor = std::min(c.floor, truth.at(f, j).dot(c.up));
  if (c.floor == std::numeric_limits<double>::max()) c.floor = 0;
  return c;
}

// Stick figures: bones between each point and its parent (StickBones).
using Bone = StickBone;

const Rgb& SideColor(Side s) {
  return s == Side::kLeft ? kLeft : s == Side::kRight ? kRight : kCentre;
}

std::vector<double> Speeds(const GlobalPositions& p, int joint, double fps) {
  std::vector<double> out;
  if (joint < 0) return out;
  for (int f = 0; f + 1 < p.num_frames; ++f)
    out.push_back((p.at(f + 1, joint) - p.at(f, joint)).norm() * fps);
  return out;
}

std::string Format(const char* fmt, double a) {
  char b[64];
  std::snprintf(b, sizeof b, fmt, a);
  return b;
}

}  // namespace

ContactSheetLegendLayout LayoutContactSheetLegend(const Skeleton& sk) {
  const std::vector<Side> sides = JointSides(sk);
  ContactSheetLegendLayout out;
  out.joints = {FindJoint(sk, sides, Side::kLeft, {"hand", "wrist"}),
                FindJoint(sk, sides, Side::kRight, {"hand", "wrist"}),
                FindJoint(sk, sides, Side::kLeft, {"heel", "ankle", "foot"}),
                FindJoint(sk, sides, Side::kRight, {"heel", "ankle", "foot"})};
  const char* const parts[] = {"left hand", "right hand", "left foot",
                               "right foot"};
  for (std::size_t l = 0; l < out.joints.size(); ++l) {
    if (out.joints[l] < 0) continue;
    out.labels.push_back(std::string(parts[l]) + " (" +
                         sk.joints[out.joints[l]].name + ")");
  }
  out.labels.push_back("key-frame");
  // Right of the title, up to the plot's right edge (as WriteContactSheet).
  const double left = kContactSheetPlotLeft +
                      Canvas::TextWidth(kContactSheetPlotTitle, 14, true) + 30;
  const double right = kContactSheetWidth - kContactSheetPlotRightMargin;
  out.boxes = LayoutLegendRows(out.labels, out.kLabelSize, left, right, 0,
                               out.kRowHeight);
  for (const LegendBox& b : out.boxes)
    out.rows = std::max(
        out.rows, static_cast<int>(std::lround(b.y / out.kRowHeight)) + 1);
  return out;
}

Status WriteContactSheet(const TakeSummary& s, const std::string& path) {
  const int total = static_cast<int>(s.keyframes.size());
  if (total == 0) return InvalidArgument("the take has no key-frames to draw");
  std::vector<int> shown =
      total <= kContactSheetMaxPoses
          ? SampleFrameIndices(total, total)
          : SampleFrameIndices(total, kContactSheetMaxPoses);
  const GlobalPositions keys = ComputeGlobalPositions(s.key_poses, true);
  const GlobalPositions truth = ComputeGlobalPositions(s.truth, true);
  const std::vector<Side> sides = JointSides(s.truth.skeleton);
  const std::vector<Bone> bones = StickBones(s.truth.skeleton, sides);
  const std::vector<char> drawn = DrawnPoints(bones, keys.points_per_frame);
  const Camera cam = ChooseCamera(s, keys, truth, drawn);

  // One scale for every cell: the widest reach about the root and the
  // highest point above the floor over the shown poses.
  double reach = 1, height = 1;
  for (int i : shown) {
    const double rx = keys.at(i, cam.centre).dot(cam.right);
    for (int j = 0; j < keys.points_per_frame; ++j) {
      if (!drawn[j]) continue;
      reach = std::max(reach, std::abs(keys.at(i, j).dot(cam.right) - rx));
      height = std::max(height, keys.at(i, j).dot(cam.up) - cam.floor);
    }
  }
  const int columns = 12, margin = 20;
  const double cell_w = (kContactSheetWidth - 2.0 * margin) / columns;
  const double figure_h = 170, cell_h = figure_h + 44;
  const int rows = (static_cast<int>(shown.size()) + columns - 1) / columns;
  const ContactSheetLegendLayout legend =
      LayoutContactSheetLegend(s.truth.skeleton);
  // The title and the legend's first row sit above the plot; each further
  // row of the legend moves the plot down.
  const double legend_extra = (legend.rows - 1) * legend.kRowHeight;
  const double header = 78,
               plot_top = header + rows * cell_h + 30 + legend_extra,
               plot_h = 300;
  const int canvas_h = static_cast<int>(plot_top + plot_h + 90);
  Canvas c(kContactSheetWidth, canvas_h);
  const double scale =
      std::min((cell_w - 16) / (2 * reach), (figure_h - 14) / height);

  c.Color({0, 0, 0});
  c.Text(margin, 30,
         s.take.session + " / " + s.take.name + "  —  " +
             Format("%.2f s", s.truth.duration_s()) + " at " +
             Format("%g fps", s.take.fps),
         20, 0, true);
  char line[512];
  std::snprintf(
      line, sizeof line,
      "%d key-frames (%.2f per s; the model places %g per s in each "
      "window), merged from %zu windows of model %lld \"%s\" (%s, "
      "%s spacing). Reconstruction MPJPE %.2f (data units). Grey: the "
      "original pose at each key-frame's time.%s",
      total, s.keyframes_per_s, s.model_keyframes_per_s, s.window_starts.size(),
      static_cast<long long>(s.model.id), s.model.name.c_str(),
      s.model.variant.c_str(), s.model.spacing.c_str(), s.mpjpe,
      static_cast<int>(shown.size()) < total ? " Evenly chosen poses shown."
                                             : "");
  c.Color({0.25, 0.25, 0.25});
  c.Text(margin, 56, line, 13);

  for (std::size_t n = 0; n < shown.size(); ++n) {
    const int i = shown[n];
    const TakeKeyframe& k = s.keyframes[i];
    const double x0 = margin + (n % columns) * cell_w;
    const double y0 = header + (n / columns) * cell_h;
    if ((n / columns + n % columns) % 2 == 0)
      c.FillRect(x0, y0, cell_w, cell_h, {0.97, 0.97, 0.97});
    const double ground_y = y0 + figure_h - 6;
    c.Color(kGround);
    c.Line(x0 + 6, ground_y, x0 + cell_w - 6, ground_y, 1.5);
    const double rx = keys.at(i, cam.centre).dot(cam.right);
    auto px = [&](int j) {
      return x0 + cell_w / 2 + (keys.at(i, j).dot(cam.right) - rx) * scale;
    };
    auto py = [&](int j) {
      return ground_y - (keys.at(i, j).dot(cam.up) - cam.floor) * scale;
    };
    // The original pose at that frame, faint, behind the key pose.
    const int tf = k.frame;
    const double trx = truth.at(tf, cam.centre).dot(cam.right);
    for (const Bone& b : bones) {
      auto tx = [&](int j) {
        return x0 + cell_w / 2 + (truth.at(tf, j).dot(cam.right) - trx) * scale;
      };
      auto ty = [&](int j) {
        return ground_y - (truth.at(tf, j).dot(cam.up) - cam.floor) * scale;
      };
      c.Color({0.82, 0.82, 0.82});
      c.Line(tx(b.from), ty(b.from), tx(b.to), ty(b.to), 4);
    }
    // Far side first so the near limbs are drawn over it.
    for (Side pass : {Side::kLeft, Side::kCentre, Side::kRight}) {
      for (const Bone& b : bones) {
        if (b.side != pass) continue;
        c.Color(SideColor(b.side));
        c.Line(px(b.from), py(b.from), px(b.to), py(b.to), 2.6);
      }
    }
    c.Color({0, 0, 0});
    c.Text(x0 + cell_w / 2, y0 + figure_h + 14,
           Format("%.2f s", k.time_s) + "  f" + std::to_string(k.source_frame),
           12, 0.5, true);
    c.Color({0.35, 0.35, 0.35});
    c.Text(
        x0 + cell_w / 2, y0 + figure_h + 31,
        (k.code >= 0 ? "code " + std::to_string(k.code) : std::string("AE")) +
            "  #" + std::to_string(i + 1),
        11, 0.5);
  }

  // Hands and feet speed over the take, key-frame times marked.
  const GlobalPositions tp = ComputeGlobalPositions(s.truth);
  const Rgb inks[] = {kLeft, kRight, kFootL, kFootR};
  std::vector<std::pair<int, Rgb>> limbs;
  for (std::size_t l = 0; l < legend.joints.size(); ++l)
    limbs.push_back({legend.joints[l], inks[l]});
  std::vector<std::vector<double>> speeds;
  double top = 1;
  for (const auto& l : limbs) {
    speeds.push_back(Speeds(tp, l.first, s.fps));
    for (double v : speeds.back()) top = std::max(top, v);
  }
  const double seconds = std::max(s.truth.duration_s(), 1e-6);
  const double left = kContactSheetPlotLeft,
               right = kContactSheetWidth - kContactSheetPlotRightMargin;
  c.Frame(left, plot_top, right, plot_top + plot_h, 0, seconds, 0, top * 1.05);
  c.Axes(16, 5, false, "time in the take (s)", "speed (data units / s)");
  for (const TakeKeyframe& k : s.keyframes) {
    c.Color(kKeyLine);
    c.Line(c.X(k.time_s), plot_top, c.X(k.time_s), plot_top + plot_h, 1.2);
  }
  std::vector<std::pair<Rgb, std::string>> items;
  for (std::size_t l = 0; l < limbs.size(); ++l) {
    if (limbs[l].first < 0) continue;
    std::vector<double> xs;
    for (std::size_t f = 0; f < speeds[l].size(); ++f)
      xs.push_back((f + 0.5) / s.fps);
    c.Polyline(xs, speeds[l], limbs[l].second, 1.8);
    items.push_back({limbs[l].second, legend.labels[items.size()]});
  }
  items.push_back({kKeyLine, legend.labels.back()});
  const double title_y = plot_top - 10 - legend_extra;
  c.Color({0, 0, 0});
  c.Text(left, title_y, kContactSheetPlotTitle, 14, 0, true);
  std::vector<LegendBox> boxes = legend.boxes;
  for (LegendBox& b : boxes) b.y += title_y;
  c.Legend(boxes, items, legend.kLabelSize);
  if (Status st = PrepareOutputPath(path); !st.ok()) return st;
  return c.Write(path);
}

// The UI's take page (web/) saved with its data inlined: the same player,
// timeline and key-frame strip as `mocapdb serve` shows, from the same JSON
// shapes as its routes, without a server or network.
Status WriteHtmlPage(const TakeSummary& s, const std::string& path) {
  using nlohmann::json;
  json take = TakeJson(s.take);
  take["skeleton"] = PlayerSkeletonJson(MakePlayerSkeleton(s.truth.skeleton));
  take["keyframes"] = true;
  const json data = {
      {"take", take},
      {"motion",
       PlayerMotionJson(s.take.id, MakePlayerSkeleton(s.truth.skeleton),
                        MakePlayerMotion(s.truth, s.up), 0)},
      {"keyframes", KeyframesPlayerJson(s)}};
  const std::string page = OfflineTakePage(
      data.dump(-1, ' ', false, json::error_handler_t::replace));
  if (page.empty()) return Status(StatusCode::kInternal, "the UI is missing");
  return WriteTextFile(path, page);
}

}  // namespace mocapdb
