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

#include "engine/motion/analysis.h"
#include "engine/motion/forward_kinematics.h"
#include "engine/motion/motion_ops.h"
#include "engine/plot/canvas.h"
#include "query/browse.h"

namespace mocapdb {
namespace {

constexpr Rgb kLeft{0.0, 0.42, 0.74}, kRight{0.84, 0.30, 0.10},
    kCentre{0.22, 0.22, 0.22}, kKeyLine{0.47, 0.67, 0.19},
    kGround{0.55, 0.55, 0.55}, kFootL{0.30, 0.60, 0.90},
    kFootR{0.95, 0.55, 0.35};

enum class Side { kCentre, kLeft, kRight };

std::string Lower(std::string s) {
  for (char& c : s)
    c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

// Left or right by name, for joints that have a mirror partner.
std::vector<Side> JointSides(const Skeleton& skeleton) {
  const std::vector<int> partner = FindMirrorPartners(skeleton);
  std::vector<Side> out(skeleton.num_joints(), Side::kCentre);
  for (int j = 0; j < skeleton.num_joints(); ++j) {
    if (partner[j] == j) continue;
    const std::string n = Lower(skeleton.joints[j].name);
    const bool left = n.find("left") != std::string::npos ||
                      (n.find("right") == std::string::npos &&
                       (n[0] == 'l' || n.find("_l") != std::string::npos ||
                        n.find(".l") != std::string::npos));
    out[j] = left ? Side::kLeft : Side::kRight;
  }
  return out;
}

// The first joint (not a finger or toe) whose name has any pattern, on a side.
int FindJoint(const Skeleton& s, const std::vector<Side>& sides, Side side,
              const std::vector<const char*>& patterns) {
  for (const char* p : patterns) {
    for (int j = 0; j < s.num_joints(); ++j) {
      const std::string n = Lower(s.joints[j].name);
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

Camera ChooseCamera(const TakeSummary& s, const GlobalPositions& keys,
                    const GlobalPositions& truth) {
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
      const Eigen::Vector2d h = offset(f, j) - mean[j];
      cov += h * h.transpose();
    }
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(cov);
  const Eigen::Vector2d v = eig.eigenvectors().col(1);  // largest
  c.right = (v.x() * e1 + v.y() * e2).normalized();
  c.floor = std::numeric_limits<double>::max();
  for (const Eigen::Vector3d& p : truth.xyz)
    c.floor = std::min(c.floor, p.dot(c.up));
  if (truth.xyz.empty()) c.floor = 0;
  return c;
}

// Stick figure of frame f: bones between each point and its parent.
struct Bone {
  int from, to;
  Side side;
};

// A root that is not the reference joint (Bandai's joint_Root on the floor)
// is a placement marker, not a body part: no bones from it.
std::vector<Bone> Bones(const Skeleton& s, const std::vector<Side>& sides) {
  std::vector<Bone> out;
  const bool marker_root = FindReferenceJoint(s) != 0;
  for (int j = 1; j < s.num_joints(); ++j) {
    if (marker_root && s.joints[j].parent == 0) continue;
    out.push_back({s.joints[j].parent, j, sides[j]});
  }
  for (std::size_t e = 0; e < s.end_sites.size(); ++e) {
    const int p = s.end_sites[e].parent;
    out.push_back({p, s.num_joints() + static_cast<int>(e), sides[p]});
  }
  return out;
}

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

Status WriteContactSheet(const TakeSummary& s, const std::string& path) {
  const int total = static_cast<int>(s.keyframes.size());
  if (total == 0) return InvalidArgument("the take has no key-frames to draw");
  std::vector<int> shown =
      total <= kContactSheetMaxPoses
          ? SampleFrameIndices(total, total)
          : SampleFrameIndices(total, kContactSheetMaxPoses);
  const GlobalPositions keys = ComputeGlobalPositions(s.key_poses, true);
  const GlobalPositions truth = ComputeGlobalPositions(s.truth, true);
  const Camera cam = ChooseCamera(s, keys, truth);
  const std::vector<Side> sides = JointSides(s.truth.skeleton);
  const std::vector<Bone> bones = Bones(s.truth.skeleton, sides);

  // One scale for every cell: the widest reach about the root and the
  // highest point above the floor over the shown poses.
  double reach = 1, height = 1;
  for (int i : shown) {
    const double rx = keys.at(i, cam.centre).dot(cam.right);
    for (int j = 0; j < keys.points_per_frame; ++j) {
      reach = std::max(reach, std::abs(keys.at(i, j).dot(cam.right) - rx));
      height = std::max(height, keys.at(i, j).dot(cam.up) - cam.floor);
    }
  }
  const int columns = 12, margin = 20;
  const double cell_w = (kContactSheetWidth - 2.0 * margin) / columns;
  const double figure_h = 170, cell_h = figure_h + 44;
  const int rows = (static_cast<int>(shown.size()) + columns - 1) / columns;
  const double header = 78, plot_top = header + rows * cell_h + 30,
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
  const Skeleton& sk = s.truth.skeleton;
  const GlobalPositions tp = ComputeGlobalPositions(s.truth);
  const std::vector<std::pair<int, Rgb>> limbs = {
      {FindJoint(sk, sides, Side::kLeft, {"hand", "wrist"}), kLeft},
      {FindJoint(sk, sides, Side::kRight, {"hand", "wrist"}), kRight},
      {FindJoint(sk, sides, Side::kLeft, {"heel", "ankle", "foot"}), kFootL},
      {FindJoint(sk, sides, Side::kRight, {"heel", "ankle", "foot"}), kFootR}};
  std::vector<std::vector<double>> speeds;
  double top = 1;
  for (const auto& l : limbs) {
    speeds.push_back(Speeds(tp, l.first, s.fps));
    for (double v : speeds.back()) top = std::max(top, v);
  }
  const double seconds = std::max(s.truth.duration_s(), 1e-6);
  const double left = 90, right = kContactSheetWidth - 30;
  c.Frame(left, plot_top, right, plot_top + plot_h, 0, seconds, 0, top * 1.05);
  c.Axes(16, 5, false, "time in the take (s)", "speed (data units / s)");
  for (const TakeKeyframe& k : s.keyframes) {
    c.Color(kKeyLine);
    c.Line(c.X(k.time_s), plot_top, c.X(k.time_s), plot_top + plot_h, 1.2);
  }
  std::vector<std::pair<Rgb, std::string>> legend;
  for (std::size_t l = 0; l < limbs.size(); ++l) {
    if (limbs[l].first < 0) continue;
    std::vector<double> xs;
    for (std::size_t f = 0; f < speeds[l].size(); ++f)
      xs.push_back((f + 0.5) / s.fps);
    c.Polyline(xs, speeds[l], limbs[l].second, 1.8);
    legend.push_back({limbs[l].second, sk.joints[limbs[l].first].name});
  }
  legend.push_back({kKeyLine, "key-frame"});
  c.Color({0, 0, 0});
  c.Text(left, plot_top - 10, "Hands and feet speed (ground truth)", 14, 0,
         true);
  // One row above the plot, right-aligned.
  double lx = right - 130.0 * legend.size();
  for (const auto& item : legend) {
    c.Legend(lx, plot_top - 10, {item});
    lx += 130;
  }
  if (Status st = PrepareOutputPath(path); !st.ok()) return st;
  return c.Write(path);
}

Status WriteHtmlPage(const TakeSummary& s, const std::string& path) {
  using nlohmann::json;
  const GlobalPositions keys = ComputeGlobalPositions(s.key_poses, true);
  const GlobalPositions truth = ComputeGlobalPositions(s.truth, true);
  const GlobalPositions recon = ComputeGlobalPositions(s.reconstruction, true);
  const Camera cam = ChooseCamera(s, keys, truth);
  const std::vector<Side> sides = JointSides(s.truth.skeleton);
  const std::vector<Bone> bones = Bones(s.truth.skeleton, sides);
  // Projected to 2D (right, height above the floor), one decimal.
  auto project = [&](const GlobalPositions& g) {
    json frames = json::array();
    for (int f = 0; f < g.num_frames; ++f) {
      json pts = json::array();
      for (int j = 0; j < g.points_per_frame; ++j) {
        pts.push_back(std::round(g.at(f, j).dot(cam.right) * 10) / 10);
        pts.push_back(std::round((g.at(f, j).dot(cam.up) - cam.floor) * 10) /
                      10);
      }
      frames.push_back(pts);
    }
    return frames;
  };
  json bone_list = json::array();
  for (const Bone& b : bones)
    bone_list.push_back({b.from, b.to,
                         b.side == Side::kLeft    ? 1
                         : b.side == Side::kRight ? 2
                                                  : 0});
  json key_list = json::array();
  for (const TakeKeyframe& k : s.keyframes)
    key_list.push_back({{"time_s", k.time_s},
                        {"frame", k.frame},
                        {"source_frame", k.source_frame},
                        {"code", k.code},
                        {"windows", k.windows.size()}});
  const json data = {{"take", s.take.session + " / " + s.take.name},
                     {"model", s.model.name + " (" + s.model.variant + ", " +
                                   s.model.spacing + ")"},
                     {"fps", s.fps},
                     {"centre", cam.centre},
                     {"mpjpe", s.mpjpe},
                     {"kfps", s.keyframes_per_s},
                     {"bones", bone_list},
                     {"keyframes", key_list},
                     {"key_poses", project(keys)},
                     {"truth", project(truth)},
                     {"reconstruction", project(recon)}};
  std::string page = R"HTML(<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<title>mocapdb: key-frames</title>
<style>
body{font-family:sans-serif;margin:16px;color:#222}
h1{font-size:20px;margin:0 0 4px}
#info{color:#555;font-size:13px;margin-bottom:10px}
#strip{display:flex;flex-wrap:wrap;gap:4px}
.key{border:1px solid #ddd;background:#fafafa;cursor:pointer;text-align:center;font-size:11px}
.key.on{border-color:#78ab30;background:#eef6e4}
#player{margin-top:14px}
button{font-size:14px}
</style></head><body>
<h1 id="title"></h1><div id="info"></div>
<div id="strip"></div>
<div id="player">
<canvas id="view" width="900" height="360"></canvas><br>
<button id="play">pause</button>
<input id="seek" type="range" min="0" value="0" style="width:700px">
<span id="time"></span>
<label><input id="truth" type="checkbox" checked> original (grey)</label>
</div>
<script>
const D = )HTML";
  page += data.dump();
  page += R"HTML(;
const colors = ['#383838', '#006bbd', '#d64d1a'];
document.getElementById('title').textContent = D.take;
document.getElementById('info').textContent =
  D.keyframes.length + ' key-frames (' + D.kfps.toFixed(2) + ' per s), model ' +
  D.model + ', reconstruction MPJPE ' + D.mpjpe.toFixed(2) +
  ' (data units). Click a key pose to jump to it.';
let range = [1e9, -1e9], top = 1;
for (const f of D.truth) for (let i = 0; i < f.length; i += 2) {
  range[0] = Math.min(range[0], f[i]); range[1] = Math.max(range[1], f[i]);
  top = Math.max(top, f[i + 1]);
}
function draw(ctx, pts, w, h, scale, ox, color, width) {
  for (const b of D.bones) {
    ctx.strokeStyle = color || colors[b[2]]; ctx.lineWidth = width;
    ctx.beginPath();
    ctx.moveTo(ox + pts[2 * b[0]] * scale, h - 8 - pts[2 * b[0] + 1] * scale);
    ctx.lineTo(ox + pts[2 * b[1]] * scale, h - 8 - pts[2 * b[1] + 1] * scale);
    ctx.stroke();
  }
}
const strip = document.getElementById('strip');
const cells = [];
D.keyframes.forEach((k, i) => {
  const div = document.createElement('div'); div.className = 'key';
  const cv = document.createElement('canvas'); cv.width = 90; cv.height = 130;
  const ctx = cv.getContext('2d'); ctx.lineCap = 'round';
  const p = D.key_poses[i];
  let reach = 1;
  for (let j = 0; j < p.length; j += 2) reach = Math.max(reach, Math.abs(p[j] - p[2 * D.centre]));
  const s = Math.min(80 / (2 * reach), 115 / top);
  ctx.strokeStyle = '#aaa'; ctx.beginPath(); ctx.moveTo(4, 122); ctx.lineTo(86, 122); ctx.stroke();
  draw(ctx, p, 90, 130, s, 45 - p[2 * D.centre] * s, null, 2);
  div.appendChild(cv);
  div.appendChild(document.createElement('br'));
  div.appendChild(document.createTextNode(k.time_s.toFixed(2) + ' s' +
      (k.code >= 0 ? ' · code ' + k.code : '')));
  div.onclick = () => { frame = k.frame; playing = false; update(); };
  strip.appendChild(div); cells.push(div);
});
const view = document.getElementById('view'), vctx = view.getContext('2d');
vctx.lineCap = 'round';
const seek = document.getElementById('seek');
seek.max = D.reconstruction.length - 1;
let frame = 0, playing = true, last = 0;
const vscale = Math.min((view.width - 40) / Math.max(range[1] - range[0], 1),
                        (view.height - 20) / top);
function update() {
  vctx.clearRect(0, 0, view.width, view.height);
  vctx.strokeStyle = '#999'; vctx.lineWidth = 1;
  vctx.beginPath(); vctx.moveTo(0, view.height - 8);
  vctx.lineTo(view.width, view.height - 8); vctx.stroke();
  const ox = 20 - range[0] * vscale;
  if (document.getElementById('truth').checked)
    draw(vctx, D.truth[frame], view.width, view.height, vscale, ox, '#c8c8c8', 4);
  draw(vctx, D.reconstruction[frame], view.width, view.height, vscale, ox, null, 2.5);
  seek.value = frame;
  document.getElementById('time').textContent = (frame / D.fps).toFixed(2) + ' s';
  let nearest = 0;
  D.keyframes.forEach((k, i) => { if (k.frame <= frame) nearest = i; });
  cells.forEach((c, i) => c.classList.toggle('on', i === nearest));
  document.getElementById('play').textContent = playing ? 'pause' : 'play';
}
seek.oninput = () => { frame = +seek.value; playing = false; update(); };
document.getElementById('play').onclick = () => { playing = !playing; update(); };
document.getElementById('truth').onchange = update;
function tick(t) {
  if (playing && t - last >= 1000 / D.fps) {
    frame = (frame + 1) % D.reconstruction.length; last = t; update();
  }
  requestAnimationFrame(tick);
}
update(); requestAnimationFrame(tick);
</script></body></html>
)HTML";
  return WriteTextFile(path, page);
}

}  // namespace mocapdb
