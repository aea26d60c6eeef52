#include "indexer/synth.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>

#include "engine/motion/bvh_writer.h"
#include "engine/motion/rotations.h"
#include "indexer/synth_skeletons.h"

namespace fs = std::filesystem;

namespace mocapdb {
namespace {

constexpr double kDeg = kPi / 180.0;

enum J {
  kHips,
  kSpine,
  kSpine1,
  kSpine2,
  kNeck,
  kHead,
  kLShoulder,
  kLArm,
  kLForeArm,
  kLHand,
  kRShoulder,
  kRArm,
  kRForeArm,
  kRHand,
  kLUpLeg,
  kLLeg,
  kLFoot,
  kLToe,
  kRUpLeg,
  kRLeg,
  kRFoot,
  kRToe,
  kNumJoints
};

Eigen::Quaterniond Rx(double deg) { return AxisQuaternion(0, deg * kDeg); }
Eigen::Quaterniond Ry(double deg) { return AxisQuaternion(1, deg * kDeg); }
Eigen::Quaterniond Rz(double deg) { return AxisQuaternion(2, deg * kDeg); }

struct Style {
  double amplitude = 1, frequency = 1, speed = 1, lean = 0, head = 0,
         bounce = 1, arm_swing = 1;
};

Style StyleParams(const std::string& s) {
  Style p;
  if (s == "happy") {
    p.amplitude = 1.2, p.frequency = 1.15, p.speed = 1.1, p.lean = -4,
    p.head = -8, p.bounce = 1.8, p.arm_swing = 1.3;
  } else if (s == "tired") {
    p.amplitude = 0.7, p.frequency = 0.8, p.speed = 0.7, p.lean = 14,
    p.head = 18, p.bounce = 0.6, p.arm_swing = 0.5;
  } else if (s == "proud") {
    p.amplitude = 1.05, p.frequency = 0.95, p.speed = 1.0, p.lean = -8,
    p.head = -12, p.bounce = 1.0, p.arm_swing = 1.5;
  }
  return p;
}

// A smooth random signal in [-1, 1]: three sinusoids of random phase.
struct Wobble {
  double f[3], ph[3];
  double operator()(double t) const {
    double v = 0;
    for (int i = 0; i < 3; ++i) v += std::sin(2 * kPi * f[i] * t + ph[i]);
    return v / 3;
  }
};

}  // namespace

const std::vector<std::string>& SynthContents() {
  static const std::vector<std::string> k = {"walk", "run", "jump", "wave",
                                             "turn"};
  return k;
}
const std::vector<std::string>& SynthStyles() {
  static const std::vector<std::string> k = {"normal", "happy", "tired",
                                             "proud"};
  return k;
}

Skeleton SynthSkeleton() {
  struct Def {
    const char* name;
    int parent;
    double x, y, z;
  };
  const Def defs[kNumJoints] = {
      {"Hips", -1, 0, 0, 0},
      {"Spine", kHips, 0, 10, 0},
      {"Spine1", kSpine, 0, 12, 0},
      {"Spine2", kSpine1, 0, 12, 0},
      {"Neck", kSpine2, 0, 15, 0},
      {"Head", kNeck, 0, 10, 0},
      {"LeftShoulder", kSpine2, 4, 10, 0},
      {"LeftArm", kLShoulder, 14, 0, 0},
      {"LeftForeArm", kLArm, 28, 0, 0},
      {"LeftHand", kLForeArm, 25, 0, 0},
      {"RightShoulder", kSpine2, -4, 10, 0},
      {"RightArm", kRShoulder, -14, 0, 0},
      {"RightForeArm", kRArm, -28, 0, 0},
      {"RightHand", kRForeArm, -25, 0, 0},
      {"LeftUpLeg", kHips, 9, -5, 0},
      {"LeftLeg", kLUpLeg, 0, -42, 0},
      {"LeftFoot", kLLeg, 0, -42, 0},
      {"LeftToeBase", kLFoot, 0, -8, 13},
      {"RightUpLeg", kHips, -9, -5, 0},
      {"RightLeg", kRUpLeg, 0, -42, 0},
      {"RightFoot", kRLeg, 0, -42, 0},
      {"RightToeBase", kRFoot, 0, -8, 13},
  };
  Skeleton s;
  for (const Def& d : defs) {
    Joint j;
    j.name = d.name;
    j.parent = d.parent;
    j.offset = Eigen::Vector3d(d.x, d.y, d.z);
    j.rotation_order = EulerOrder::kZXY;
    if (d.parent < 0) {
      j.channels = {ChannelType::kXposition, ChannelType::kYposition,
                    ChannelType::kZposition};
    }
    j.channels.insert(j.channels.end(),
                      {ChannelType::kZrotation, ChannelType::kXrotation,
                       ChannelType::kYrotation});
    s.joints.push_back(j);
  }
  s.end_sites = {{kHead, {0, 15, 0}},
                 {kLHand, {15, 0, 0}},
                 {kRHand, {-15, 0, 0}},
                 {kLToe, {0, 0, 7}},
                 {kRToe, {0, 0, 7}}};
  return s;
}

const std::vector<SynthSkeletonInfo>& SynthSkeletons() {
  static const std::vector<SynthSkeletonInfo> k = [] {
    std::vector<SynthSkeletonInfo> out = {
        {"default",
         "mocapdb's own 22-joint humanoid: one joint per canonical part, "
         "T-pose, Y-up, ZXY, cm"}};
    for (const auto& c : synth_skeletons::Conventions()) {
      out.push_back({c.name, c.description});
    }
    return out;
  }();
  return k;
}

Result<Skeleton> SynthSkeleton(const std::string& name) {
  if (name == "default") return SynthSkeleton();
  return synth_skeletons::ConventionSkeleton(name);
}

Result<Motion> SynthesizeTake(const std::string& content,
                              const std::string& style, double seconds,
                              double fps, std::uint64_t seed,
                              const std::string& skeleton) {
  if (skeleton != "default") {
    // Checked first so that a bad name is reported without the work.
    if (Result<Skeleton> s = SynthSkeleton(skeleton); !s.ok())
      return s.status();
    Result<Motion> m = SynthesizeTake(content, style, seconds, fps, seed);
    if (!m.ok()) return m.status();
    return synth_skeletons::Retarget(*m, skeleton);
  }
  const auto& contents = SynthContents();
  if (std::find(contents.begin(), contents.end(), content) == contents.end())
    return InvalidArgument("synth: unknown content '" + content + "'");
  const auto& styles = SynthStyles();
  if (std::find(styles.begin(), styles.end(), style) == styles.end())
    return InvalidArgument("synth: unknown style '" + style + "'");
  if (!(seconds > 0 && seconds <= 3600) || !(fps >= 1 && fps <= 1000))
    return InvalidArgument(
        "synth: seconds must be in (0, 3600], fps in [1, 1000]");

  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  auto around = [&](double v, double rel) {
    return v * (1 + rel * (2 * u(rng) - 1));
  };
  const Style st = StyleParams(style);
  const double amp = around(st.amplitude, 0.1);
  const double freq_scale = around(st.frequency, 0.08);
  const double phase0 = 2 * kPi * u(rng);
  double heading = 360 * u(rng);
  Eigen::Vector3d pos(200 * (u(rng) - 0.5), 0, 200 * (u(rng) - 0.5));
  const double turn_sign = u(rng) < 0.5 ? -1 : 1;
  std::vector<Wobble> wobble(kNumJoints * 3);
  for (Wobble& w : wobble) {
    for (int i = 0; i < 3; ++i) {
      w.f[i] = 0.2 + 0.8 * u(rng);
      w.ph[i] = 2 * kPi * u(rng);
    }
  }

  Motion m;
  m.skeleton = SynthSkeleton();
  m.fps = fps;
  m.Resize(static_cast<int>(std::lround(seconds * fps)) + 1);
  const double dt = 1.0 / fps;
  const bool locomotion =
      content == "walk" || content == "run" || content == "turn";
  double cycle_hz = content == "run" ? 1.4 : content == "turn" ? 0.8 : 0.9;
  cycle_hz *= freq_scale;
  double speed = content == "run"    ? 340
                 : content == "walk" ? 125
                 : content == "turn" ? 45
                                     : 0;
  speed *= st.speed * around(1, 0.1);
  const double hip_amp = (content == "run" ? 40 : 24) * amp;
  const double knee_amp = (content == "run" ? 75 : 38) * amp;
  const double arm_amp = (content == "run" ? 35 : 18) * amp * st.arm_swing;
  const double elbow = content == "run" ? 85 : 15;
  const double jump_period = around(1.6, 0.1) / freq_scale;
  const double wave_hz = around(1.8, 0.1) * freq_scale;

  for (int f = 0; f < m.num_frames; ++f) {
    const double t = f * dt;
    const double phi = 2 * kPi * cycle_hz * t + phase0;
    auto noise = [&](int j, int axis, double deg) {
      return deg * wobble[j * 3 + axis](t);
    };
    std::vector<Eigen::Quaterniond> r(kNumJoints,
                                      Eigen::Quaterniond::Identity());
    double root_y = 97, pelvis_pitch = 0, forward_lean = st.lean;
    double l_hip = 0, r_hip = 0, l_knee = 3, r_knee = 3, l_ankle = 0,
           r_ankle = 0;
    double l_arm_x = 0, r_arm_x = 0, l_arm_down = 80, r_arm_down = 80;
    double l_elbow = elbow, r_elbow = elbow, r_forearm_wave = 0;

    if (locomotion) {
      l_hip = -hip_amp * std::sin(phi);
      r_hip = hip_amp * std::sin(phi);
      l_knee = 5 + knee_amp * std::max(0.0, std::sin(phi - 0.6 * kPi));
      r_knee = 5 + knee_amp * std::max(0.0, std::sin(phi + 0.4 * kPi));
      l_ankle = 10 * std::sin(phi + 0.5);
      r_ankle = -10 * std::sin(phi + 0.5);
      l_arm_x = arm_amp * std::sin(phi);
      r_arm_x = -arm_amp * std::sin(phi);
      root_y -=
          (content == "run" ? 6 : 2.5) * st.bounce * std::abs(std::cos(phi));
      if (content == "run") forward_lean += 10;
      if (content == "turn") heading += turn_sign * 70 * freq_scale * dt;
      if (content == "walk") heading += 4 * std::sin(0.3 * t + phase0) * dt;
    } else if (content == "jump") {
      const double c = std::fmod(t + phase0 / (2 * kPi) * jump_period,
                                 jump_period) /
                       jump_period;  // 0..1
      const double h = 40 * amp * st.bounce;
      if (c < 0.35) {  // crouch, then extend
        const double k = std::sin(c / 0.35 * kPi);
        root_y -= 25 * amp * k;
        l_hip = r_hip = -45 * amp * k;
        l_knee = r_knee = 80 * amp * k;
        l_ankle = r_ankle = -25 * k;
        l_arm_x = r_arm_x = 40 * k;
      } else if (c < 0.75) {  // flight: ballistic
        const double s = (c - 0.35) / 0.4;
        root_y += 4 * h * s * (1 - s);
        l_knee = r_knee = 20 * std::sin(s * kPi);
        l_arm_x = r_arm_x = -120 * amp * std::sin(s * kPi);
        l_arm_down = r_arm_down = 80 - 40 * std::sin(s * kPi);
      } else {  // landing
        const double k = std::sin((c - 0.75) / 0.25 * kPi);
        root_y -= 15 * k;
        l_hip = r_hip = -25 * k;
        l_knee = r_knee = 45 * k;
      }
    } else {  // wave: idle sway, right arm up and forearm waving
      root_y += 0.8 * std::sin(2 * kPi * 0.25 * t);
      pelvis_pitch = 2 * std::sin(2 * kPi * 0.2 * t);
      r_arm_down = -60 * amp;
      r_elbow = 35;
      r_forearm_wave = 30 * amp * std::sin(2 * kPi * wave_hz * t);
      l_arm_x = 3 * std::sin(2 * kPi * 0.2 * t);
    }

    // Root: heading about Y, small sway; forward motion along the heading.
    const Eigen::Quaterniond yaw = Ry(heading);
    pos += yaw * Eigen::Vector3d(0, 0, speed * dt);
    r[kHips] = yaw * Rx(pelvis_pitch + noise(kHips, 0, 1)) *
               Rz(3 * amp * std::sin(phi) * (locomotion ? 1 : 0));
    const double spine = forward_lean / 3;
    r[kSpine] = Rx(spine + noise(kSpine, 0, 1.5)) *
                Ry(locomotion ? -6 * amp * std::sin(phi) : 0);
    r[kSpine1] = Rx(spine + noise(kSpine1, 0, 1));
    r[kSpine2] = Rx(spine + noise(kSpine2, 0, 1));
    r[kNeck] = Rx(st.head / 2 - forward_lean / 2 + noise(kNeck, 0, 2));
    r[kHead] = Rx(st.head / 2 + noise(kHead, 0, 3)) * Ry(noise(kHead, 1, 5));
    r[kLArm] = Rx(l_arm_x + noise(kLArm, 0, 3)) * Rz(-l_arm_down);
    r[kRArm] = Rx(r_arm_x + noise(kRArm, 0, 3)) * Rz(r_arm_down);
    r[kLForeArm] = Ry(-(l_elbow + noise(kLForeArm, 1, 4)));
    r[kRForeArm] = Rz(-r_forearm_wave) * Ry(r_elbow + noise(kRForeArm, 1, 4));
    r[kLHand] = Rx(noise(kLHand, 0, 8));
    r[kRHand] = Rx(noise(kRHand, 0, 8));
    r[kLUpLeg] = Rx(l_hip + noise(kLUpLeg, 0, 1.5));
    r[kRUpLeg] = Rx(r_hip + noise(kRUpLeg, 0, 1.5));
    r[kLLeg] = Rx(l_knee);
    r[kRLeg] = Rx(r_knee);
    r[kLFoot] = Rx(l_ankle);
    r[kRFoot] = Rx(r_ankle);
    for (int j = 0; j < kNumJoints; ++j) m.rotation(f, j) = r[j].normalized();
    m.translation(f, kHips) = Eigen::Vector3d(pos.x(), root_y, pos.z());
  }
  return m;
}

Result<SynthReport> WriteSynthTakes(const std::string& out_dir,
                                    const SynthOptions& opt) {
  if (opt.takes < 1 || opt.takes > 100000)
    return InvalidArgument("synth: --takes must be between 1 and 100000");
  if (!(opt.min_seconds > 0) || opt.max_seconds < opt.min_seconds)
    return InvalidArgument("synth: need 0 < min seconds <= max seconds");
  if (Result<Skeleton> s = SynthSkeleton(opt.skeleton); !s.ok()) {
    return s.status();
  }
  std::error_code ec;
  fs::create_directories(out_dir, ec);
  if (ec) return IoError(out_dir + ": cannot create: " + ec.message());
  SynthReport report;
  std::mt19937_64 rng(opt.seed);
  std::uniform_real_distribution<double> u(0, 1);
  const auto& contents = SynthContents();
  const auto& styles = SynthStyles();
  std::map<std::string, int> counter;
  for (int i = 0; i < opt.takes; ++i) {
    const std::string& content = contents[i % contents.size()];
    const std::string& style = styles[rng() % styles.size()];
    const double seconds =
        opt.min_seconds + (opt.max_seconds - opt.min_seconds) * u(rng);
    Result<Motion> m =
        SynthesizeTake(content, style, seconds, opt.fps, rng(), opt.skeleton);
    if (!m.ok()) return m.status();
    char stem[128];
    std::snprintf(stem, sizeof stem, "synth_%s_%s_%03d", content.c_str(),
                  style.c_str(), ++counter[content + style]);
    const fs::path bvh = fs::path(out_dir) / (std::string(stem) + ".bvh");
    BvhWriteOptions w;
    w.angle_decimals = 4;
    w.position_decimals = 4;
    if (Status s = WriteBvhFile(*m, bvh.string(), w); !s.ok()) return s;
    std::ofstream side(fs::path(out_dir) / (std::string(stem) + ".json"));
    side << "{\"content\": \"" << content << "\", \"style\": \"" << style;
    if (opt.skeleton != "default")
      side << "\", \"skeleton\": \"" << opt.skeleton;
    side << "\"}\n";
    if (!side) return IoError(bvh.string() + ": cannot write its sidecar");
    report.files.push_back(bvh.string());
    report.frames += m->num_frames;
  }
  return report;
}

}  // namespace mocapdb
