#include "engine/motion/skeleton_map.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <sstream>

#include "engine/motion/forward_kinematics.h"
#include "engine/motion/skeleton_map_names.h"

namespace mocapdb {
namespace {

using skeleton_names::NameInfo;
using skeleton_names::Role;
using skeleton_names::Side;
using P = BodyPart;
using Vec = Eigen::Vector3d;

// Weight of a name's say against geometry in chain labelling: names win
// whenever they speak, geometry breaks ties and labels unnamed chains.
constexpr double kNameWeight = 3.0;
constexpr double kSkipPenalty = 1.5;
// A limb chain needs at least this many counted joints to be a leg or an
// arm (thigh, shin, foot; upper arm, forearm, hand).
constexpr int kLimbDepth = 3;
constexpr int kGeometryFrames = 16;

std::string Fmt(const char* fmt, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, fmt, v);
  return buf;
}

// ---------------------------------------------------------------------------
// What the skeleton is: names, tree, positions, per joint.
struct Model {
  const Skeleton* s = nullptr;
  int nj = 0, ne = 0;
  std::vector<std::vector<int>> kids;
  std::vector<std::vector<int>> sites;  // end-site indices per joint
  std::vector<NameInfo> names;
  std::vector<Vec> rest;         // rest-pose points (joints, then end sites)
  std::vector<Vec> geo;          // the pose geometry is read from
  std::vector<char> coincident;  // zero offset: at its parent's position
  std::vector<double> longest;   // longest downward path, preferring unflagged
  std::vector<int> depth;        // counted joints on the deepest path
  bool standing = false;
  std::string pose_source = "the rest pose";
  bool pose_from_frame = false;
  bool any_names = false;  // some joint's name plays a body role

  const Vec& pos(int point) const { return geo[point]; }
  bool counted(int j) const { return !coincident[j] && !names[j].flagged(); }
};

Model BuildModel(const Skeleton& s) {
  Model m;
  m.s = &s;
  m.nj = s.num_joints();
  m.ne = static_cast<int>(s.end_sites.size());
  m.kids.resize(m.nj);
  m.sites.resize(m.nj);
  for (int j = 1; j < m.nj; ++j) {
    if (s.joints[j].parent >= 0) m.kids[s.joints[j].parent].push_back(j);
  }
  for (int e = 0; e < m.ne; ++e) m.sites[s.end_sites[e].parent].push_back(e);
  const std::string prefix = skeleton_names::CommonPrefix(s);
  for (const Joint& j : s.joints) {
    m.names.push_back(skeleton_names::AnalyseName(j.name, prefix));
    if (m.names.back().any_role()) m.any_names = true;
  }
  // Rest pose: identity rotations, offsets as declared.
  std::vector<Eigen::Quaterniond> rot(m.nj, Eigen::Quaterniond::Identity());
  std::vector<Vec> trans(m.nj);
  for (int j = 0; j < m.nj; ++j) trans[j] = s.joints[j].offset;
  m.rest.resize(m.nj + m.ne);
  std::vector<Eigen::Quaterniond> grot(m.nj);
  if (m.nj > 0) {
    ForwardKinematicsFrameWithEndSites(s, rot.data(), trans.data(),
                                       m.rest.data(), grot.data());
  }
  m.geo = m.rest;
  std::vector<double> lengths;
  for (int j = 1; j < m.nj; ++j) {
    const double l = s.joints[j].offset.norm();
    if (l > 0) lengths.push_back(l);
  }
  std::sort(lengths.begin(), lengths.end());
  const double scale = lengths.empty() ? 1.0 : lengths[lengths.size() / 2];
  m.coincident.assign(m.nj, 0);
  for (int j = 1; j < m.nj; ++j) {
    m.coincident[j] = s.joints[j].offset.norm() <= 1e-3 * scale;
  }
  m.longest.assign(m.nj, 0);
  m.depth.assign(m.nj, 0);
  for (int j = m.nj - 1; j >= 0; --j) {  // children follow their parents
    double best = 0;
    int best_depth = 0;
    for (int e : m.sites[j])
      best = std::max(best, s.end_sites[e].offset.norm());
    for (int c : m.kids[j]) {
      const double l = s.joints[c].offset.norm() + m.longest[c];
      if (!m.names[c].flagged()) best = std::max(best, l);
      best_depth = std::max(best_depth, m.depth[c]);
    }
    m.longest[j] = best;
    m.depth[j] = best_depth + (m.counted(j) ? 1 : 0);
  }
  return m;
}

std::vector<int> LimbChildren(const Model& m, int j) {
  std::vector<int> out;
  for (int c : m.kids[j]) {
    if (m.depth[c] >= kLimbDepth) out.push_back(c);
  }
  return out;
}

// Joints of the subtree under `root` (root included), depth first.
std::vector<int> Subtree(const Model& m, int root) {
  std::vector<int> out, stack = {root};
  while (!stack.empty()) {
    const int j = stack.back();
    stack.pop_back();
    out.push_back(j);
    for (int c : m.kids[j]) stack.push_back(c);
  }
  return out;
}

bool SubtreeHasJunction(const Model& m, int j) {
  for (int x : Subtree(m, j)) {
    if (LimbChildren(m, x).size() >= 2) return true;
  }
  return false;
}

// Joints along the longest path down from `start` (unflagged children
// first), with the last joint's longest end site appended as a point.
std::vector<int> MainPath(const Model& m, int start) {
  std::vector<int> path;
  int x = start;
  while (true) {
    path.push_back(x);
    int next = -1;
    double best = -1;
    bool best_flagged = true;
    for (int c : m.kids[x]) {
      const double l = m.s->joints[c].offset.norm() + m.longest[c];
      const bool flagged = m.names[c].flagged();
      if (next < 0 || (best_flagged && !flagged) ||
          (flagged == best_flagged && l > best)) {
        next = c;
        best = l;
        best_flagged = flagged;
      }
    }
    if (next < 0) break;
    x = next;
  }
  int site = -1;
  for (int e : m.sites[x]) {
    if (site < 0 ||
        m.s->end_sites[e].offset.norm() > m.s->end_sites[site].offset.norm()) {
      site = e;
    }
  }
  if (site >= 0) path.push_back(m.nj + site);
  return path;
}

bool InSubtree(const Skeleton& s, int joint, int root) {
  for (int p = joint; p >= 0; p = s.joints[p].parent) {
    if (p == root) return true;
  }
  return false;
}

double BranchNameScore(const Model& m, int root,
                       std::initializer_list<Role> roles) {
  double sum = 0;
  for (int j : Subtree(m, root)) {
    for (Role r : roles) sum += m.names[j].role[r];
  }
  return sum;
}

// ---------------------------------------------------------------------------
// Stage 1: the hips and the three chains that leave them.
struct Trunk {
  int hips = -1;      // the pelvis joint
  int junction = -1;  // where the legs leave (the hips, or Biped's Spine)
  int legs[2] = {-1, -1};
  int spine = -1;  // first joint of the spine branch below the junction
  int chest = -1;  // where the arms leave
  int arms[2] = {-1, -1};
  int head_branch = -1;  // child of chest the head hangs from, or -1
  std::string error;
};

// Descends from the hips through single limb children to the joint where
// the legs and the spine part.
int LegJunction(const Model& m, int hips) {
  int x = hips;
  while (true) {
    const std::vector<int> limbs = LimbChildren(m, x);
    if (limbs.size() != 1) return x;
    x = limbs[0];
  }
}

// Splits a junction's limb children into the spine branch (the one with a
// further junction: the arms) and two legs (names first, lowest end next).
bool SplitTrunk(const Model& m, int junction, Trunk* t) {
  std::vector<int> limbs = LimbChildren(m, junction);
  if (limbs.size() < 2) return false;
  int spine = -1;
  double spine_score = -1;
  for (int c : limbs) {
    if (!SubtreeHasJunction(m, c)) continue;
    const double s =
        BranchNameScore(m, c,
                        {skeleton_names::kRoleSpine, skeleton_names::kRoleHead,
                         skeleton_names::kRoleNeck}) +
        BranchNameScore(
            m, c, {skeleton_names::kRoleUpperArm, skeleton_names::kRoleHand});
    if (s > spine_score) {
      spine = c;
      spine_score = s;
    }
  }
  if (spine < 0) return false;
  // Legs: names first; else the chains that end lowest, along the spine's
  // direction in the rest pose (feet below the hips).
  const std::vector<int> spine_path = MainPath(m, spine);
  const Vec up = m.rest[spine_path.back()] - m.rest[junction];
  struct Candidate {
    double names, end_height;
    int joint;
  };
  std::vector<Candidate> legs;
  for (int c : limbs) {
    if (c == spine) continue;
    const double names =
        BranchNameScore(m, c,
                        {skeleton_names::kRoleThigh, skeleton_names::kRoleShin,
                         skeleton_names::kRoleFoot, skeleton_names::kRoleToe});
    const int end = MainPath(m, c).back();
    legs.push_back({names, (m.rest[end] - m.rest[junction]).dot(up), c});
  }
  if (legs.size() < 2) {
    t->spine = spine;
    if (legs.size() == 1) t->legs[0] = legs[0].joint;
    return false;
  }
  std::stable_sort(legs.begin(), legs.end(),
                   [](const Candidate& a, const Candidate& b) {
                     if (a.names != b.names) return a.names > b.names;
                     return a.end_height < b.end_height;
                   });
  t->spine = spine;
  t->legs[0] = legs[0].joint;
  t->legs[1] = legs[1].joint;
  return true;
}

// A game rig's legs may end at the shin (RobotExpressive: UpperLeg ->
// LowerLeg, its feet IK controls elsewhere), too short for a limb chain.
// Only when no full trunk is found: a joint with a spine branch (the arms
// leave further up) and two children of two or more joints named like legs.
// Names are required here; an unnamed two-joint branch is no leg.
constexpr int kShortLegDepth = 2;

Trunk FindShortLegTrunk(const Model& m) {
  using namespace skeleton_names;
  Trunk t;
  for (int j = 0; j < m.nj; ++j) {
    int spine = -1;
    std::vector<std::pair<double, int>> legs;  // names, joint
    for (int c : m.kids[j]) {
      if (m.depth[c] >= kLimbDepth && SubtreeHasJunction(m, c)) {
        if (spine >= 0) {
          spine = -2;  // two spines: not this joint
          break;
        }
        spine = c;
        continue;
      }
      if (m.depth[c] < kShortLegDepth) continue;
      const double leg =
          BranchNameScore(m, c, {kRoleThigh, kRoleShin, kRoleFoot, kRoleToe});
      const double arm = BranchNameScore(
          m, c, {kRoleUpperArm, kRoleForearm, kRoleHand, kRoleHead});
      if (leg > 0 && leg > arm) legs.push_back({leg, c});
    }
    if (spine < 0 || legs.size() < 2) continue;
    std::stable_sort(
        legs.begin(), legs.end(),
        [](const auto& a, const auto& b) { return a.first > b.first; });
    // The pelvis: the junction, or its spine child when that is named so
    // (RobotExpressive's Body -> Hips -> Abdomen, the legs leaving Body).
    const bool child_named = m.names[spine].role[kRolePelvis] > 0 &&
                             m.names[j].role[kRolePelvis] <= 0;
    t.hips = child_named ? spine : j;
    t.junction = j;
    t.spine = child_named ? -1 : spine;
    if (child_named) {
      // The spine starts above the named pelvis.
      const std::vector<int> up = LimbChildren(m, spine);
      if (up.size() != 1) continue;
      t.spine = up[0];
    }
    t.legs[0] = legs[0].second;
    t.legs[1] = legs[1].second;
    return t;
  }
  return Trunk();
}

Trunk FindTrunk(const Model& m, int pelvis_override) {
  Trunk t;
  // Named (or overridden) pelvis joints first, kept even when the legs
  // leave a joint below them (Biped's Pelvis -> Spine -> thighs); then, by
  // topology, every joint nearest the root first, taken as the junction
  // itself so that dummy roots above it stay out.
  std::vector<std::pair<int, bool>> candidates;  // joint, named
  if (pelvis_override >= 0) {
    candidates.push_back({pelvis_override, true});
  } else {
    for (int j = 0; j < m.nj; ++j) {
      if (m.names[j].role[skeleton_names::kRolePelvis] > 0 &&
          m.names[j].side == Side::kNone) {
        candidates.push_back({j, true});
      }
    }
    for (int j = 0; j < m.nj; ++j) candidates.push_back({j, false});
  }
  for (const auto& [h, named] : candidates) {
    Trunk attempt;
    const int junction = LegJunction(m, h);
    const int hips = named ? h : junction;
    if (!SplitTrunk(m, junction, &attempt)) {
      if (t.spine < 0 && attempt.spine >= 0) {
        t = attempt;
        t.hips = hips;
        t.junction = junction;
      }
      if (pelvis_override >= 0) break;
      continue;
    }
    attempt.hips = hips;
    attempt.junction = junction;
    return attempt;
  }
  if (pelvis_override < 0) {
    Trunk short_legs = FindShortLegTrunk(m);
    if (short_legs.hips >= 0) return short_legs;
  }
  if (t.hips >= 0 && t.legs[0] >= 0) {
    t.error = "only one leg chain leaves the hips ('" +
              m.s->joints[t.hips].name + "')";
  } else if (t.hips >= 0) {
    t.error =
        "no leg chains leave the hips ('" + m.s->joints[t.hips].name + "')";
  } else {
    t.error =
        "no joint from which two leg chains and a spine chain leave (the "
        "hips of a humanoid)";
  }
  t.legs[1] = -1;
  return t;
}

double SubtreeSize(const Model& m, int root) {
  return static_cast<double>(Subtree(m, root).size());
}

// Stage 2: up the spine branch to the joint the arms leave from; picks the
// two arms among its limb children (arm names, else the most alike pair)
// and the branch the head hangs from.
void FindArms(const Model& m, Trunk* t) {
  int x = t->spine;
  while (true) {
    const std::vector<int> limbs = LimbChildren(m, x);
    if (limbs.size() >= 2) break;
    if (limbs.empty()) {
      t->error = "no arm chains leave the spine";
      return;
    }
    x = limbs[0];
  }
  t->chest = x;
  std::vector<int> limbs = LimbChildren(m, x);
  auto arm_names = [&](int c) {
    return BranchNameScore(
        m, c,
        {skeleton_names::kRoleClavicle, skeleton_names::kRoleUpperArm,
         skeleton_names::kRoleForearm, skeleton_names::kRoleHand});
  };
  auto head_names = [&](int c) {
    return BranchNameScore(
        m, c, {skeleton_names::kRoleHead, skeleton_names::kRoleNeck});
  };
  int a = -1, b = -1;
  double best = -1e300;
  for (std::size_t i = 0; i < limbs.size(); ++i) {
    for (std::size_t k = i + 1; k < limbs.size(); ++k) {
      const int ci = limbs[i], ck = limbs[k];
      // Alike: same depth, length and size (mirror images).
      const double li = m.longest[ci] + m.s->joints[ci].offset.norm();
      const double lk = m.longest[ck] + m.s->joints[ck].offset.norm();
      const double alike =
          -std::abs(std::log((li + 1e-9) / (lk + 1e-9))) -
          0.2 * std::abs(m.depth[ci] - m.depth[ck]) -
          0.1 * std::abs(std::log(SubtreeSize(m, ci) / SubtreeSize(m, ck)));
      const double score =
          kNameWeight * (arm_names(ci) + arm_names(ck) - 2 * head_names(ci) -
                         2 * head_names(ck)) +
          alike;
      if (score > best) {
        best = score;
        a = ci;
        b = ck;
      }
    }
  }
  t->arms[0] = a;
  t->arms[1] = b;
  // The head: the remaining child with head names, else the longest.
  double head_best = -1;
  for (int c : m.kids[x]) {
    if (c == a || c == b) continue;
    const double s = 1000 * head_names(c) + m.longest[c] +
                     m.s->joints[c].offset.norm() -
                     (m.names[c].flagged() ? 1e6 : 0);
    if (s > head_best) {
      head_best = s;
      t->head_branch = c;
    }
  }
}

// ---------------------------------------------------------------------------
// Stage 3: a pose to read geometry from. The rest pose when it stands (legs
// opposite the spine); else the most standing of a few frames.
struct Pose {
  Vec up = Vec::UnitY();  // unit, pelvis -> head in this pose
  bool standing = false;
  bool rest_standing = false;  // the rest pose itself stands
};

double StandingScore(const std::vector<Vec>& pts, int hips, int head,
                     int foot_a, int foot_b) {
  const Vec up = pts[head] - pts[hips];
  if (up.norm() < 1e-12) return -1;
  double worst = 1;
  for (int f : {foot_a, foot_b}) {
    const Vec d = pts[f] - pts[hips];
    if (d.norm() < 1e-12) return -1;
    worst = std::min(worst, -up.normalized().dot(d.normalized()));
  }
  return worst;  // cos of (180 deg - angle between spine and leg)
}

Pose ChoosePose(Model* m, const Motion* motion, int hips, int head, int foot_a,
                int foot_b) {
  Pose pose;
  // cos 120 deg: each leg points at least 120 degrees away from the spine.
  constexpr double kStanding = 0.5;
  double score = StandingScore(m->rest, hips, head, foot_a, foot_b);
  pose.rest_standing = score >= kStanding;
  if (score < kStanding && motion != nullptr && motion->num_frames > 0 &&
      motion->num_joints() == m->nj) {
    std::vector<Vec> pts(m->nj + m->ne);
    std::vector<Eigen::Quaterniond> rot(m->nj);
    for (int f : SampleFrameIndices(motion->num_frames, kGeometryFrames)) {
      ForwardKinematicsFrameWithEndSites(
          *m->s, &motion->rotations[motion->index(f, 0)],
          &motion->translations[motion->index(f, 0)], pts.data(), rot.data());
      const double sc = StandingScore(pts, hips, head, foot_a, foot_b);
      if (sc > score + 1e-9) {
        score = sc;
        m->geo = pts;
        m->pose_source = "frame " + std::to_string(f);
        m->pose_from_frame = true;
      }
    }
  }
  m->standing = score >= kStanding;
  const Vec up = m->geo[head] - m->geo[hips];
  if (up.norm() > 1e-12) pose.up = up.normalized();
  pose.standing = m->standing;
  return pose;
}

Vec Horizontal(const Vec& v, const Vec& up) { return v - v.dot(up) * up; }

// ---------------------------------------------------------------------------
// Stage 4: labelling a limb chain. Picks increasing points for the four
// labels, scoring names (weighted) and geometry (proportions, where a
// clavicle sits).
struct ChainPt {
  int point = -1;
  bool site = false;
  bool skippable = false;  // coincident or flagged: free to pass over
  bool coincident = false;
};

// The first points of a limb's main path: every label sits within a dozen
// joints of the limb's start (clavicle to hand, thigh to toe, with twist and
// zero-offset joints between), and labelling is quartic in the count.
constexpr int kMaxChainPoints = 16;

std::vector<ChainPt> ChainPoints(const Model& m, int root) {
  std::vector<ChainPt> pts;
  for (int p : MainPath(m, root)) {
    if (static_cast<int>(pts.size()) == kMaxChainPoints) break;
    ChainPt c;
    c.point = p;
    c.site = p >= m.nj;
    if (!c.site) {
      c.coincident = m.coincident[p];
      c.skippable = c.coincident || m.names[p].flagged();
    }
    pts.push_back(c);
  }
  return pts;
}

struct ChainLabels {
  int idx[4] = {-1, -1, -1, -1};  // into the chain points; idx[0] may be -1
  double score = -1e300;
  double name_total = 0;  // the names' say: negative when they contradict
  bool named[4] = {};     // the label's own name supports it
};

double NameSay(const Model& m, Role role, const ChainPt& p) {
  if (p.site) return 0;
  const NameInfo& n = m.names[p.point];
  if (n.flagged()) return -1;
  if (n.role[role] > 0) return n.role[role];
  float s;
  n.best_role(&s);
  return s >= 0.9f ? -1 : 0;
}

enum class LimbKind { kArm, kLeg };

struct LimbQuery {
  const Model* m;
  const std::vector<ChainPt>* pts;
  LimbKind kind;
  Role roles[4];
  int attach;  // the joint the chain hangs from
  Vec up;
};

// Score of one labelling (idx[0] may be -1 for an arm: no clavicle), or
// nullopt when it is not allowed; *names gets the names' say alone.
std::optional<double> ScoreLabels(const LimbQuery& q, const int (&idx)[4],
                                  double* names) {
  const Model& m = *q.m;
  const std::vector<ChainPt>& pts = *q.pts;
  const bool arm = q.kind == LimbKind::kArm;
  double score = 0;
  *names = 0;
  for (int k = 0; k < 4; ++k) {
    if (idx[k] < 0) continue;
    const ChainPt& p = pts[idx[k]];
    if (p.site && k < 3) return std::nullopt;  // only hand/toe: an end site
    const double say = NameSay(m, q.roles[k], p);
    *names += say;
    score += kNameWeight * say;
    if (p.site) score -= 0.3;
    // A zero-offset joint adds no bone; only a clavicle at the chain's
    // start (at the spine, like CMU's LeftCollar) is one without its name
    // saying so.
    const bool clavicle_start = arm && k == 0 && idx[k] == 0;
    if (p.coincident && say <= 0 && !clavicle_start) score -= 2;
  }
  for (int i = 0; i < idx[3]; ++i) {
    const bool assigned = i == idx[0] || i == idx[1] || i == idx[2];
    if (!assigned && !pts[i].skippable) score -= kSkipPenalty;  // passed over
  }
  auto len = [&](int a, int b) {
    return (m.pos(pts[a].point) - m.pos(pts[b].point)).norm();
  };
  // Past the hand or toe only a short stretch is left (fingers, a toe
  // tip), never another limb bone.
  double rest = 0;
  for (int i = idx[3] + 1; i < static_cast<int>(pts.size()); ++i) {
    rest += len(i - 1, i);
  }
  if (arm) {
    const double upper = len(idx[1], idx[2]), fore = len(idx[2], idx[3]);
    if (upper <= 0 || fore <= 0) return std::nullopt;
    score -= 0.5 * std::abs(std::log(upper / fore / 1.08));
    if (rest > 1.2 * fore) score -= 1.5;
    // A clavicle starts near the midline, a shoulder joint well out to the
    // side (both relative to the upper arm's length).
    if (idx[0] >= 0) {
      const Vec off = m.pos(pts[idx[0]].point) - m.pos(q.attach);
      score += Horizontal(off, q.up).norm() < 0.5 * upper ? 0.5 : -1.0;
    } else {
      const Vec off = m.pos(pts[idx[1]].point) - m.pos(q.attach);
      if (Horizontal(off, q.up).norm() < 0.2 * upper) score -= 1.0;
    }
  } else {
    const double thigh = len(idx[0], idx[1]), shin = len(idx[1], idx[2]);
    if (thigh <= 0 || shin <= 0) return std::nullopt;
    const double foot = std::max(len(idx[2], idx[3]), 0.01 * shin);
    score -= 0.5 * std::abs(std::log(thigh / shin / 1.02));
    score -= 0.3 * std::abs(std::log(foot / shin / 0.33));
    if (rest > 0.8 * shin) score -= 1.5;
  }
  return score;
}

// Picks increasing chain points for the four labels (clavicle, upper arm,
// forearm, hand; or thigh, shin, foot, toe) with the best score: names
// weighted, then proportions and where a clavicle sits.
ChainLabels LabelLimb(const Model& m, const std::vector<ChainPt>& pts,
                      LimbKind kind, int attach, const Vec& up) {
  using namespace skeleton_names;
  const bool arm = kind == LimbKind::kArm;
  const LimbQuery q{
      &m,
      &pts,
      kind,
      {arm ? kRoleClavicle : kRoleThigh, arm ? kRoleUpperArm : kRoleShin,
       arm ? kRoleForearm : kRoleFoot, arm ? kRoleHand : kRoleToe},
      attach,
      up};
  const int n = static_cast<int>(pts.size());
  ChainLabels best;
  for (int i0 = arm ? -1 : 0; i0 < n; ++i0) {
    for (int i1 = i0 + 1; i1 < n; ++i1) {
      for (int i2 = i1 + 1; i2 < n; ++i2) {
        for (int i3 = i2 + 1; i3 < n; ++i3) {
          const int idx[4] = {i0, i1, i2, i3};
          double names = 0;
          const std::optional<double> score = ScoreLabels(q, idx, &names);
          if (!score || *score <= best.score) continue;
          best.score = *score;
          best.name_total = names;
          for (int k = 0; k < 4; ++k) {
            best.idx[k] = idx[k];
            best.named[k] =
                idx[k] >= 0 && NameSay(m, q.roles[k], pts[idx[k]]) > 0;
          }
        }
      }
    }
  }
  return best;
}

// A leg of two or three points (thigh, shin, maybe a foot joint): the
// labels in order, the rest unmapped. Only from FindShortLegTrunk, whose
// legs are named, so the names' say is kept for the checks.
ChainLabels LabelShortLeg(const Model& m, const std::vector<ChainPt>& pts) {
  using namespace skeleton_names;
  ChainLabels out;
  const Role roles[3] = {kRoleThigh, kRoleShin, kRoleFoot};
  out.name_total = 0;
  for (int k = 0; k < 3 && k < static_cast<int>(pts.size()); ++k) {
    if (pts[k].site) break;  // a foot is a joint, never an end site
    out.idx[k] = k;
    const double say = NameSay(m, roles[k], pts[k]);
    out.named[k] = say > 0;
    out.name_total += say;
  }
  return out;
}

// The last label a limb has (the hand or toe; a short leg's shin or foot).
int LastLabel(const ChainLabels& l) {
  for (int k = 3; k >= 0; --k)
    if (l.idx[k] >= 0) return l.idx[k];
  return -1;
}

// Side a chain's names give: the majority of its joints' side tokens.
Side NameSide(const Model& m, const std::vector<ChainPt>& pts) {
  int left = 0, right = 0;
  for (const ChainPt& p : pts) {
    if (p.site) continue;
    if (m.names[p.point].side == Side::kLeft) ++left;
    if (m.names[p.point].side == Side::kRight) ++right;
  }
  if (left > right) return Side::kLeft;
  if (right > left) return Side::kRight;
  return Side::kNone;
}

// ---------------------------------------------------------------------------
// Stage 5: the spine, neck and head along the path hips -> chest -> head.
struct SpineLabels {
  std::vector<int> spine;  // spine joints used, bottom-up (1..3 of them)
  std::vector<char> spine_named;
  int neck = -1, head = -1;  // points; head may be an end site
  bool neck_named = false, head_named = false;
  std::vector<std::pair<int, std::string>> skipped;  // joint, reason
  std::string error;
};

double Dist(const Model& m, int a, int b) {
  return (m.pos(a) - m.pos(b)).norm();
}

// Joints from the hips (exclusive) up to the chest, then on into the head
// branch; the head branch's end site, if any.
struct SpinePath {
  std::vector<int> joints;
  int chest = -1;  // index of the chest in joints
  int tail_site = -1;
  int size() const { return static_cast<int>(joints.size()); }
};

SpinePath BuildSpinePath(const Model& m, const Trunk& t) {
  SpinePath path;
  for (int x = t.chest; x >= 0 && x != t.hips; x = m.s->joints[x].parent) {
    path.joints.push_back(x);
  }
  std::reverse(path.joints.begin(), path.joints.end());
  path.chest = path.size() - 1;
  if (t.head_branch >= 0) {
    for (int p : MainPath(m, t.head_branch)) {
      if (p < m.nj) {
        path.joints.push_back(p);
      } else {
        path.tail_site = p;
      }
    }
  }
  return path;
}

// An unnamed last joint that only marks the top of the head (Mixamo's
// HeadTop_End renamed): a leaf without an end site of its own, at the end
// of a bone much longer than the one below.
bool LooksLikeEndMarker(const Model& m, const Trunk& t, const SpinePath& path,
                        int last) {
  const int l = path.joints[last];
  const int p = path.joints[last - 1];
  if (last <= path.chest + 1 || m.names[l].any_role() || !m.kids[l].empty()) {
    return false;
  }
  double site_len = 0;
  for (int e : m.sites[l]) {
    site_len = std::max(site_len, m.s->end_sites[e].offset.norm());
  }
  int below = t.hips;  // the nearest point under p that is not at p
  for (int k = last - 2; k >= 0; --k) {
    if (Dist(m, path.joints[k], p) > 0) {
      below = path.joints[k];
      break;
    }
  }
  const double last_bone = Dist(m, l, p);
  return site_len <= 0.3 * last_bone && last_bone > 1.4 * Dist(m, p, below);
}

// The head: the last joint named so; else the last joint of the head
// branch once end markers are dropped; else the chest's end site. Returns
// its index in the path (-1 when it is an end site or missing).
int FindHead(const Model& m, const Trunk& t, const SpinePath& path,
             SpineLabels* out) {
  using namespace skeleton_names;
  for (int i = path.size() - 1; i > path.chest; --i) {
    if (m.names[path.joints[i]].role[kRoleHead] > 0) {
      out->head = path.joints[i];
      out->head_named = true;
      return i;
    }
  }
  int last = path.size() - 1;
  while (last > path.chest && m.names[path.joints[last]].flagged()) {
    out->skipped.push_back(
        {path.joints[last], m.names[path.joints[last]].flag_reason()});
    --last;
  }
  if (last > path.chest && LooksLikeEndMarker(m, t, path, last)) {
    out->skipped.push_back({path.joints[last], "end joint"});
    --last;
  }
  if (last > path.chest) {
    out->head = path.joints[last];
    return last;
  }
  if (path.tail_site >= 0 && t.head_branch >= 0) {
    out->head = path.tail_site;
    return -1;
  }
  int site = -1;
  for (int e : m.sites[t.chest]) {
    if (site < 0 ||
        m.s->end_sites[e].offset.norm() > m.s->end_sites[site].offset.norm()) {
      site = e;
    }
  }
  if (site >= 0) out->head = m.nj + site;
  return -1;
}

// The neck: the lowest joint below the head named so with an offset of its
// own (CMU's zero-offset "lowerneck" and PFNN's "Neck" give way to the
// next); else the first joint above the chest; -1 for none.
int FindNeck(const Model& m, const SpinePath& path, int head_limit,
             SpineLabels* out) {
  using namespace skeleton_names;
  for (int i = 0; i < head_limit; ++i) {
    const int j = path.joints[i];
    if (m.names[j].role[kRoleNeck] > 0 && !m.coincident[j]) {
      out->neck = j;
      out->neck_named = true;
      return i;
    }
  }
  for (int i = path.chest + 1; i < head_limit; ++i) {
    if (m.counted(path.joints[i])) {
      out->neck = path.joints[i];
      return i;
    }
  }
  return -1;
}

// Lowest and highest of the candidates; spine_mid the one nearest the
// canonical fraction of the way up (by length along the chain).
std::vector<int> PickSpine(const Model& m, const std::vector<int>& cands,
                           SpineLabels* out) {
  if (cands.size() <= 2) return cands;
  std::vector<double> arc(cands.size(), 0);
  for (std::size_t i = 1; i < cands.size(); ++i) {
    arc[i] = arc[i - 1] + Dist(m, cands[i], cands[i - 1]);
  }
  const double want =
      RestFractionBetween(P::kSpineMid, P::kSpineLower, P::kSpineUpper);
  std::size_t mid = 1;
  for (std::size_t i = 1; i + 1 < cands.size(); ++i) {
    if (std::abs(arc[i] / arc.back() - want) <
        std::abs(arc[mid] / arc.back() - want)) {
      mid = i;
    }
  }
  for (std::size_t i = 1; i + 1 < cands.size(); ++i) {
    if (i != mid) {
      out->skipped.push_back({cands[i], "spine joint between mapped parts"});
    }
  }
  return {cands.front(), cands[mid], cands.back()};
}

// The spine (1-3 joints), neck and head along hips -> chest -> head.
SpineLabels LabelSpine(const Model& m, const Trunk& t) {
  using namespace skeleton_names;
  SpineLabels out;
  const SpinePath path = BuildSpinePath(m, t);
  const int head_idx = FindHead(m, t, path, &out);
  const int head_limit = head_idx > path.chest ? head_idx : path.size();
  const int neck_idx = FindNeck(m, path, head_limit, &out);
  // Spine candidates: below the neck (or up to the chest), with offsets of
  // their own, not named neck or head.
  const int spine_end = neck_idx >= 0 ? neck_idx : path.chest + 1;
  std::vector<int> cands;
  for (int i = 0; i < spine_end; ++i) {
    const int j = path.joints[i];
    if (m.coincident[j]) {
      out.skipped.push_back({j, "zero offset"});
    } else if (m.names[j].flagged()) {
      out.skipped.push_back({j, m.names[j].flag_reason()});
    } else if (m.names[j].role[kRoleNeck] > 0 ||
               m.names[j].role[kRoleHead] > 0) {
      out.skipped.push_back({j, "neck joint between mapped parts"});
    } else {
      cands.push_back(j);
    }
  }
  for (int i = spine_end; i < head_limit; ++i) {
    if (i != neck_idx) {
      out.skipped.push_back(
          {path.joints[i], m.coincident[path.joints[i]]
                               ? "zero offset"
                               : "neck joint between mapped parts"});
    }
  }
  if (cands.empty()) {
    out.error = "no spine joint between the hips and the arms";
    return out;
  }
  out.spine = PickSpine(m, cands, &out);
  for (int j : out.spine) {
    out.spine_named.push_back(m.names[j].role[kRoleSpine] > 0 ||
                              m.names[j].role[kRolePelvis] > 0);
  }
  return out;
}

// ---------------------------------------------------------------------------
// Stage 6: left and right, and the whole mapping.
struct Limb {
  int root = -1;
  std::vector<ChainPt> pts;
  ChainLabels labels;
  Side name_side = Side::kNone;
  double lateral = 0;  // along the body's left axis, geometry pose
  bool usable = false;
  bool by_geometry = false;  // side decided by geometry alone
  std::string short_reason;  // a leg without foot or toe: why
};

constexpr BodyPart kArmParts[2][4] = {
    {P::kClavicleL, P::kUpperArmL, P::kForearmL, P::kHandL},
    {P::kClavicleR, P::kUpperArmR, P::kForearmR, P::kHandR}};
constexpr BodyPart kLegParts[2][4] = {
    {P::kThighL, P::kShinL, P::kFootL, P::kToeL},
    {P::kThighR, P::kShinR, P::kFootR, P::kToeR}};

// Forward (horizontal, unit) from the feet: heel/ankle to toe; failing that,
// where the knees bend to in the frames. Zero when neither tells.
Vec FacingDirection(const Model& m, const Limb* legs, const Vec& up,
                    const Motion* motion) {
  Vec fwd = Vec::Zero();
  double foot_len = 0;
  for (int i = 0; i < 2; ++i) {
    const Limb& l = legs[i];
    if (!l.usable || l.labels.idx[3] < 0) continue;
    const int foot = l.pts[l.labels.idx[2]].point;
    const int toe = l.pts[l.labels.idx[3]].point;
    fwd += Horizontal(m.pos(toe) - m.pos(foot), up);
    foot_len += (m.pos(toe) - m.pos(foot)).norm();
  }
  if (fwd.norm() > 0.2 * foot_len && fwd.norm() > 0) return fwd.normalized();
  if (motion == nullptr || motion->num_joints() != m.nj) return Vec::Zero();
  fwd.setZero();
  std::vector<Vec> pts(m.nj + m.ne);
  std::vector<Eigen::Quaterniond> rot(m.nj);
  for (int f : SampleFrameIndices(motion->num_frames, kGeometryFrames)) {
    ForwardKinematicsFrameWithEndSites(
        *m.s, &motion->rotations[motion->index(f, 0)],
        &motion->translations[motion->index(f, 0)], pts.data(), rot.data());
    for (int i = 0; i < 2; ++i) {
      const Limb& l = legs[i];
      if (!l.usable || l.labels.idx[2] < 0) continue;
      const Vec hip = pts[l.pts[l.labels.idx[0]].point];
      const Vec knee = pts[l.pts[l.labels.idx[1]].point];
      const Vec ankle = pts[l.pts[l.labels.idx[2]].point];
      const Vec axis = (ankle - hip).normalized();
      const Vec bend = (knee - hip) - (knee - hip).dot(axis) * axis;
      fwd += Horizontal(bend, up);
    }
  }
  return fwd.norm() > 1e-9 ? Vec(fwd.normalized()) : Vec::Zero();
}

struct Check {
  double factor = 1;
  std::vector<std::string> warnings;
  void Fail(std::string w) {
    factor *= 0.8;
    warnings.push_back(std::move(w));
  }
};

// Decides which of two limbs is the left one. Names decide when they name
// opposite sides; geometry checks them, or decides alone.
bool AssignSides(const Model& m, Limb* pair, const char* what, bool geometry,
                 double min_separation, Check* check, std::string* error) {
  Limb& a = pair[0];
  Limb& b = pair[1];
  const bool named = a.name_side != Side::kNone && b.name_side != Side::kNone &&
                     a.name_side != b.name_side;
  const bool geo_ok =
      geometry && std::abs(a.lateral - b.lateral) > min_separation;
  if (named) {
    const bool a_left = a.name_side == Side::kLeft;
    if (geo_ok && (a.lateral > b.lateral) != a_left) {
      check->Fail(std::string("the ") + what +
                  " named left sits on the right in " + m.pose_source +
                  " (names kept)");
    }
    if (!a_left) std::swap(a, b);
    return true;
  }
  if (!geo_ok) {
    *error = std::string("cannot tell the left ") + what +
             " from the right: the names carry no side and " +
             (geometry ? "the " + std::string(what) +
                             " are not apart sideways in " + m.pose_source
                       : std::string("no standing pose gives a facing "
                                     "direction"));
    return false;
  }
  if (a.lateral < b.lateral) std::swap(a, b);
  a.by_geometry = b.by_geometry = true;
  if (m.any_names) {
    check->warnings.push_back(std::string("the ") + what +
                              " carry no side in their names; sides from "
                              "the pose");
  }
  return true;
}

double PartScoreForMethod(const std::string& method, bool trap) {
  if (method == "override") return 1.0;
  if (method == "name") return trap ? 0.95 : 1.0;
  if (method == "interpolated") return 0.85;
  if (method == "topology") return 0.8;
  return 0.7;  // geometry
}

void SetPart(SkeletonMapping* map, BodyPart part, int point,
             const std::string& method, double confidence) {
  PartSource& s = map->parts[PartIndex(part)];
  s.joint = point;
  s.blend_joint = -1;
  s.blend = 0;
  s.method = method;
  s.confidence = confidence;
}

// A missing part between two mapped neighbours becomes their blend.
void Interpolate(SkeletonMapping* map, BodyPart part, BodyPart from,
                 BodyPart to) {
  PartSource& s = map->parts[PartIndex(part)];
  const PartSource& a = map->parts[PartIndex(from)];
  const PartSource& b = map->parts[PartIndex(to)];
  if (s.joint >= 0 || a.joint < 0 || b.joint < 0 || a.blend_joint >= 0 ||
      b.blend_joint >= 0) {
    return;
  }
  s.joint = a.joint;
  s.blend_joint = b.joint;
  s.blend = RestFractionBetween(part, from, to);
  s.method = "interpolated";
  s.confidence = PartScoreForMethod(s.method, false);
}

// Best guess at the convention from names each one is known by.
std::string GuessConvention(const Model& m) {
  std::set<std::string> raw, norm;
  bool mixamo_ns = false;
  for (const NameInfo& n : m.names) {
    raw.insert(n.raw);
    std::string s = n.raw;
    const std::size_t cut = s.find_last_of(":|");
    if (cut != std::string::npos) s = s.substr(cut + 1);
    norm.insert(s);
    if (n.raw.rfind("mixamorig", 0) == 0) mixamo_ns = true;
  }
  const std::string prefix = skeleton_names::CommonPrefix(*m.s);
  std::set<std::string> stripped;
  for (const std::string& s : norm) {
    std::string low = s;
    for (char& c : low)
      c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    stripped.insert(!prefix.empty() && low.rfind(prefix, 0) == 0
                        ? s.substr(prefix.size())
                        : s);
  }
  auto has = [&](std::initializer_list<const char*> names) {
    for (const char* n : names) {
      if (!stripped.count(n)) return false;
    }
    return true;
  };
  const int nj = m.nj;
  if (mixamo_ns || has({"HeadTop_End", "LeftHandThumb1", "LeftToeBase"}))
    return "mixamo";
  if (has({"joint_Root", "UpperLeg_L", "LowerArm_R"})) return "bandai";
  if (has({"LHipJoint", "lowerback", "LeftCollar", "LeftHip"})) return "cmu";
  if (has({"LHipJoint", "LowerBack", "LeftUpLeg", "Neck1"})) return "pfnn";
  if (has({"spine_01", "clavicle_l", "upperarm_l", "calf_l"})) return "unreal";
  if (has({"left_collar", "left_ankle", "spine3"}) ||
      has({"L_Collar", "L_Ankle", "Spine3"}))
    return "smpl";
  if (has({"LeftArmRoll", "LeftUpLegRoll"}) ||
      (has({"Reference", "LeftHandThumb1"}) &&
       prefix.rfind("character", 0) == 0))
    return "humanik";
  if (has({"Chest4", "RightCollar", "RightHip"})) return "xsens";
  if (has({"LeftThigh", "LeftShin", "Spine4"})) return "rokoko";
  if (has({"Ab", "LUArm", "LFArm", "LThigh"})) return "optitrack";
  if (has({"L Thigh", "L Calf", "Pelvis"}) || prefix == "bip01 " ||
      prefix == "bip001 ")
    return "max";
  if (has({"LeftCollar", "LeftShoulder", "LeftElbow", "LeftWrist", "LeftHip",
           "LeftKnee", "LeftAnkle", "Chest"}))
    return "max";
  if (has({"ToSpine", "LeftToeBase"})) return "accad";
  if (has({"Spine3", "LeftToeBase", "LeftUpLeg"}) && !has({"Spine4"}) &&
      nj == 23)
    return "totalcapture";
  if (has({"LeftUpLeg", "LeftToe", "Spine2", "LeftShoulder"}) && nj == 22)
    return "lafan1";
  if (has({"LeftUpLeg", "LeftToeBase", "Spine2", "LeftShoulder"}) && nj == 22)
    return "mocapdb";
  if (has({"LeftUpLeg", "LeftToeBase", "Spine1", "LeftShoulder"}) &&
      !has({"Spine2"}) && nj == 21)
    return "sfu";
  return "unknown";
}

// Source units from leg length (the canonical 0.93 m): the common unit that
// puts it nearest, within a plausible adult range.
double UnitsFromLegLength(double leg) {
  if (!(leg > 0)) return 0;
  static const double kUnits[] = {1.0,    0.1,    0.01,         0.001,
                                  0.0254, 0.3048, 0.0254 / 0.45};
  double best = 0, best_err = 1e300;
  for (double u : kUnits) {
    const double err = std::abs(std::log(leg * u / kCanonicalLegLengthM));
    if (err < best_err) {
      best_err = err;
      best = u;
    }
  }
  return best_err < std::log(1.6) ? best : 0;
}

// A quadruped: the spine horizontal, and the limbs leaving the chest point
// down like the legs. Tried only when the rest pose does not stand (a
// crawling human's T-pose does); with frames, in at least half of the
// sampled frames (one upright frame is no humanoid: Fox's Survey rears its
// head in frame 21, its Run has standing frames).
bool QuadrupedPose(const std::vector<Vec>& pts, const Trunk& t,
                   const Limb* arms, const Limb* legs, double* spine_leg) {
  auto end_of = [&](const Limb& l) {
    return pts[l.pts[LastLabel(l.labels)].point];
  };
  const Vec spine = pts[t.chest] - pts[t.hips];
  const Vec leg = 0.5 * (end_of(legs[0]) + end_of(legs[1])) - pts[t.hips];
  const Vec arm = 0.5 * (end_of(arms[0]) + end_of(arms[1])) - pts[t.chest];
  if (spine.norm() <= 0 || leg.norm() <= 0 || arm.norm() <= 0) return false;
  // Down: the mean of the front and hind limbs, so that a gallop's legs
  // reaching back and forth still point down; arms raised against the legs
  // give no direction.
  // The mean of two arms spread in a T-pose is no direction: legs alone.
  const Vec down = arm.norm() < 0.2 * leg.norm()
                       ? leg.normalized()
                       : Vec(leg.normalized() + arm.normalized());
  if (down.norm() < 0.5) return false;
  *spine_leg = spine.normalized().dot(down.normalized());
  return std::abs(*spine_leg) < 0.6;
}

// Of the frames tested, how many look like a quadruped's; the median
// spine-to-legs angle (degrees) in *angle.
std::pair<int, int> QuadrupedFrames(const Model& m, const Trunk& t,
                                    const Limb* arms, const Limb* legs,
                                    const Motion* motion, double* angle) {
  std::vector<double> angles;
  int yes = 0;
  auto test = [&](const std::vector<Vec>& pts) {
    double c = 0;
    if (QuadrupedPose(pts, t, arms, legs, &c)) ++yes;
    angles.push_back(std::acos(std::clamp(c, -1.0, 1.0)) * 180 / M_PI);
  };
  if (motion != nullptr && motion->num_frames > 0 &&
      motion->num_joints() == m.nj) {
    std::vector<Vec> pts(m.nj + m.ne);
    std::vector<Eigen::Quaterniond> rot(m.nj);
    for (int f : SampleFrameIndices(motion->num_frames, kGeometryFrames)) {
      ForwardKinematicsFrameWithEndSites(
          *m.s, &motion->rotations[motion->index(f, 0)],
          &motion->translations[motion->index(f, 0)], pts.data(), rot.data());
      test(pts);
    }
  } else {
    test(m.geo);
  }
  std::sort(angles.begin(), angles.end());
  *angle = angles.empty() ? 0 : angles[angles.size() / 2];
  return {yes, static_cast<int>(angles.size())};
}

// Length of a limb along its labelled points (an arm from the upper arm).
double LimbLength(const Model& m, const Limb& l, bool arm) {
  double len = 0;
  int prev = -1;
  for (int k = arm ? 1 : 0; k < 4; ++k) {
    if (l.labels.idx[k] < 0) continue;
    const int p = l.pts[l.labels.idx[k]].point;
    if (prev >= 0) len += Dist(m, prev, p);
    prev = p;
  }
  return len;
}

// Why the body is a quadruped's, or "" when it is not one: in the pose
// geometry comes from (no standing pose was found), a horizontal spine and
// four limbs of similar length (within 1.5x: a human's arm is half its
// leg) pointing down (Fox.glb: front legs 42 and hind legs 53 cm).
std::string QuadrupedReason(const Model& m, const Trunk& t, const Limb* arms,
                            const Limb* legs, const Motion* motion) {
  double angle = 0;
  const auto [yes, tested] = QuadrupedFrames(m, t, arms, legs, motion, &angle);
  // More than half the frames, and the median frame too (Bandai's and
  // LAFAN1's humans pass in 8 of 16 frames, medians 133 and 170 degrees).
  if (tested == 0 || 2 * yes <= tested || std::abs(angle - 90) > 37) return "";
  const double front =
      0.5 * (LimbLength(m, arms[0], true) + LimbLength(m, arms[1], true));
  const double hind =
      0.5 * (LimbLength(m, legs[0], false) + LimbLength(m, legs[1], false));
  if (!(front > 0 && hind > 0) ||
      std::abs(std::log(front / hind)) > std::log(1.5))
    return "";
  const std::string where = motion != nullptr
                                ? std::to_string(yes) + " of " +
                                      std::to_string(tested) + " frames sampled"
                                : m.pose_source;
  return "four limbs of similar length (front " + Fmt("%.3g", front) +
         ", hind " + Fmt("%.3g", hind) +
         " file units) point down and the spine lies across them (" +
         Fmt("%.0f", angle) +
         " degrees from where they point; a standing humanoid's is near "
         "180) in " +
         where + ": a quadruped";
}

// Why each unused joint was left out, for SkeletonMapping::skipped.
std::vector<std::string> SkippedJoints(const Model& m, const Trunk& t,
                                       const SpineLabels& spine,
                                       const Limb* legs, const Limb* arms,
                                       const SkeletonMapping& map) {
  std::vector<char> used(m.nj, 0);
  for (const PartSource& p : map.parts) {
    if (p.joint >= 0 && p.joint < m.nj) used[p.joint] = 1;
    if (p.blend_joint >= 0 && p.blend_joint < m.nj) used[p.blend_joint] = 1;
  }
  std::map<int, std::string> why;
  auto note = [&](int j, const std::string& reason) {
    if (j >= 0 && j < m.nj && !used[j] && !why.count(j)) why[j] = reason;
  };
  if (t.hips >= 0) {
    for (int p = m.s->joints[t.hips].parent; p >= 0;
         p = m.s->joints[p].parent) {
      note(p, "extra root above the hips");
    }
  }
  for (const auto& [j, reason] : spine.skipped) note(j, reason);
  auto limb = [&](const Limb& l, bool arm) {
    if (!l.usable) return;
    const int last = LastLabel(l.labels);
    for (int q = 0; q < static_cast<int>(l.pts.size()); ++q) {
      const ChainPt& p = l.pts[q];
      if (p.site) continue;
      const NameInfo& n = m.names[p.point];
      bool labelled = false;
      for (int k : l.labels.idx) labelled = labelled || k == q;
      if (labelled) {
        note(p.point, "replaced by the override");
      } else if (q < last) {
        note(p.point, p.coincident  ? "zero offset"
                      : n.flagged() ? n.flag_reason()
                                    : "between mapped parts");
      } else {
        note(p.point, n.flagged() ? n.flag_reason()
                      : arm       ? "beyond the hand"
                                  : "beyond the toe");
      }
    }
  };
  for (int i = 0; i < 2; ++i) {
    limb(legs[i], false);
    limb(arms[i], true);
  }
  const int head = map.parts[PartIndex(P::kHead)].joint;
  for (int j = 0; j < m.nj; ++j) {
    if (head >= 0 && head < m.nj && j != head && InSubtree(*m.s, j, head)) {
      note(j,
           m.names[j].flagged() ? m.names[j].flag_reason() : "above the head");
    }
  }
  for (int j = 0; j < m.nj; ++j) {
    note(j, m.names[j].flagged() ? m.names[j].flag_reason()
            : m.coincident[j]    ? "zero offset"
                                 : "not on a body chain");
  }
  std::vector<std::string> out;
  for (const auto& [j, reason] : why) {
    out.push_back(m.s->joints[j].name + " (" + reason + ")");
  }
  return out;
}

BodyPart PartAt(int index) { return AllBodyParts()[index]; }

// Index of the lowest part mapped on both legs (foot, else shin, else
// thigh), -1 for none; left side's.
int LowestLegPart(const SkeletonMapping& map) {
  for (BodyPart p : {P::kFootL, P::kShinL, P::kThighL}) {
    if (map.parts[PartIndex(p)].joint >= 0 &&
        map.parts[PartIndex(MirrorPart(p))].joint >= 0)
      return PartIndex(p);
  }
  return -1;
}

// Index of the head, else the highest spine part mapped; -1 for none.
int HighestSpinePart(const SkeletonMapping& map) {
  for (BodyPart p : {P::kHead, P::kNeck, P::kSpineUpper}) {
    if (map.parts[PartIndex(p)].joint >= 0) return PartIndex(p);
  }
  return -1;
}

// Up axis, leg length, units, consistency checks, confidence, convention.
void FinishMapping(const Model& m, const Pose& pose, const Motion* motion,
                   Check* check, SkeletonMapping* map) {
  // World up: feet -> head over the frames when there are frames, else in
  // the standing pose.
  Vec up_sum = Vec::Zero();
  std::string up_from;
  if (motion != nullptr && motion->num_frames > 0) {
    std::vector<Vec> pts(m.nj + m.ne);
    std::vector<Eigen::Quaterniond> rot(m.nj);
    for (int f : SampleFrameIndices(motion->num_frames, kGeometryFrames)) {
      ForwardKinematicsFrameWithEndSites(
          *m.s, &motion->rotations[motion->index(f, 0)],
          &motion->translations[motion->index(f, 0)], pts.data(), rot.data());
      const auto parts = PartPositions(*map, pts.data());
      // Feet to head: the legs stay upright while the torso bows, so a
      // short clip of a bow is not taken to be lying down. (A partial
      // mapping: the lowest leg part mapped, the highest spine part.)
      const int low = LowestLegPart(*map), high = HighestSpinePart(*map);
      if (low < 0 || high < 0) continue;
      const Vec feet =
          0.5 * (parts[low] + parts[PartIndex(MirrorPart(PartAt(low)))]);
      up_sum += parts[high] - feet;
    }
    up_from = "the frames";
  } else if (pose.standing) {
    up_sum = pose.up;
    up_from = "the rest pose";
  }
  if (up_sum.norm() > 0) {
    int axis = 0;
    up_sum.cwiseAbs().maxCoeff(&axis);
    map->up_axis = axis;
    map->up_sign = up_sum[axis] >= 0 ? 1 : -1;
    if (std::abs(up_sum[axis]) < 0.6 * up_sum.norm()) {
      check->warnings.push_back(
          "up is not along a coordinate axis in " + up_from + "; taken as " +
          std::string(map->up_sign > 0 ? "+" : "-") + "XYZ"[axis]);
    }
  } else {
    check->warnings.push_back(
        "no frames and no standing rest pose: world up "
        "taken as +Y");
  }
  const auto parts = PartPositions(*map, m.geo.data());
  auto at = [&](BodyPart p) { return parts[PartIndex(p)]; };
  // Heights in the standing pose: along the world's up in a frame, along the
  // body's own up in a rest pose (TotalCapture's rest lies along -Z).
  const Vec up = m.pose_from_frame ? map->up() : pose.up;
  // Leg length: thigh -> shin -> foot, plus the ankle's height: how far the
  // foot's lowest point (toe, end sites) lies beyond the ankle along the
  // shin, which is the height above the ground when standing and changes
  // with the pose only as much as the ankle bends.
  double legs_len[2] = {0, 0};
  for (int s = 0; s < 2; ++s) {
    const BodyPart thigh = s == 0 ? P::kThighL : P::kThighR;
    const BodyPart shin = s == 0 ? P::kShinL : P::kShinR;
    const BodyPart foot = s == 0 ? P::kFootL : P::kFootR;
    const int foot_joint = map->parts[PartIndex(foot)].joint;
    if (foot_joint < 0) {
      // A leg ending at the shin: the thigh in the canonical proportion.
      const double thigh_len = (at(shin) - at(thigh)).norm();
      const double canonical =
          (CanonicalRestPosition(shin) - CanonicalRestPosition(thigh)).norm();
      legs_len[s] = map->parts[PartIndex(shin)].joint >= 0
                        ? thigh_len * kCanonicalLegLengthM / canonical
                        : 0;
      continue;
    }
    double len = (at(shin) - at(thigh)).norm() + (at(foot) - at(shin)).norm();
    const Vec down = (at(foot) - at(shin)).normalized();
    double ankle = 0;
    if (foot_joint >= 0 && foot_joint < m.nj &&
        (pose.standing || m.pose_from_frame)) {
      for (int p = 0; p < m.nj + m.ne; ++p) {
        const int owner = p < m.nj ? p : m.s->end_sites[p - m.nj].parent;
        if (!InSubtree(*m.s, owner, foot_joint)) continue;
        ankle = std::max(ankle, (m.geo[p] - at(foot)).dot(down));
      }
    } else {
      ankle = (kCanonicalLegLengthM - 0.85) / 0.85 * len;  // canonical share
    }
    legs_len[s] = len + ankle;
  }
  map->leg_length = 0.5 * (legs_len[0] + legs_len[1]);
  map->units_to_m = UnitsFromLegLength(map->leg_length);
  if (map->units_to_m == 0) {
    check->warnings.push_back("leg length " + Fmt("%.4g", map->leg_length) +
                              " file units matches no common unit");
  }
  // Parts a check needs may be missing in a partial mapping: it is skipped.
  auto mapped = [&](std::initializer_list<BodyPart> ps) {
    for (BodyPart p : ps)
      if (map->parts[PartIndex(p)].joint < 0) return false;
    return true;
  };
  auto ratio_check = [&](double a, double b, const char* what) {
    if (a > 0 && b > 0 && std::abs(std::log(a / b)) > std::log(1.15)) {
      check->Fail(std::string("left and right ") + what +
                  " differ in length (" + Fmt("%.3g", a) + " vs " +
                  Fmt("%.3g", b) + ")");
    }
  };
  if (mapped(
          {P::kThighL, P::kShinL, P::kFootL, P::kThighR, P::kShinR, P::kFootR}))
    ratio_check((at(P::kShinL) - at(P::kThighL)).norm() +
                    (at(P::kFootL) - at(P::kShinL)).norm(),
                (at(P::kShinR) - at(P::kThighR)).norm() +
                    (at(P::kFootR) - at(P::kShinR)).norm(),
                "legs");
  if (mapped({P::kUpperArmL, P::kForearmL, P::kHandL, P::kUpperArmR,
              P::kForearmR, P::kHandR}))
    ratio_check((at(P::kForearmL) - at(P::kUpperArmL)).norm() +
                    (at(P::kHandL) - at(P::kForearmL)).norm(),
                (at(P::kForearmR) - at(P::kUpperArmR)).norm() +
                    (at(P::kHandR) - at(P::kForearmR)).norm(),
                "arms");
  if (pose.standing) {
    for (BodyPart f : {P::kFootL, P::kFootR}) {
      if (mapped({f, P::kPelvis}) && (at(f) - at(P::kPelvis)).dot(up) >= 0) {
        check->Fail(std::string(BodyPartName(f)) +
                    " is not below the pelvis in " + m.pose_source);
      }
    }
  } else {
    check->factor *= 0.9;
    check->warnings.push_back(
        "no standing pose (the rest pose is not one" +
        std::string(motion != nullptr ? " and no frame is"
                                      : "; no frames given") +
        "): sides and proportions come from the names alone");
  }
  double sum = 0;
  for (const PartSource& p : map->parts) sum += p.confidence;
  map->confidence = sum / kNumBodyParts * check->factor;
  for (std::string& w : check->warnings) map->warnings.push_back(std::move(w));
  if (!m.any_names) {
    map->warnings.push_back(
        "no joint name says which part it is: mapped by topology and geometry "
        "alone");
  }
  map->convention = GuessConvention(m);
}

// ---------------------------------------------------------------------------
// The stages of MapSkeleton, in order, sharing what they find.
struct Analysis {
  Model m;
  Trunk t;
  SpineLabels spine;
  Limb legs[2], arms[2];
  Pose pose;
  bool legs_sided = false, arms_sided = false;
  Check check;
  std::vector<std::string> problems;  // why parts may end up missing
  std::string not_humanoid;           // why, when it is not one

  void Problem(const std::string& p) {
    if (!p.empty() &&
        std::find(problems.begin(), problems.end(), p) == problems.end()) {
      problems.push_back(p);
    }
  }
};

// Override joint names to joints; a name the skeleton lacks is the user's
// mistake, reported with the file before anything else.
Result<std::vector<std::pair<BodyPart, int>>> ResolveOverrides(
    const Skeleton& skeleton, const SkeletonMapOverride& o) {
  std::vector<std::pair<BodyPart, int>> out;
  for (const auto& [part, name] : o.parts) {
    const int j = skeleton.FindJoint(name);
    if (j < 0) {
      return InvalidArgument(
          o.source + ": part '" + std::string(BodyPartName(part)) +
          "' names joint '" + name + "', which the skeleton does not have");
    }
    out.push_back({part, j});
  }
  return out;
}

// Stages 1-3: hips, legs, spine and arms; the spine's labels; the pose to
// read geometry from.
void FindStructure(Analysis* a, int pelvis_override, const Motion* motion) {
  const Model& m = a->m;
  a->t = FindTrunk(m, pelvis_override);
  a->Problem(a->t.error);
  if (a->t.spine >= 0) {
    FindArms(m, &a->t);
    if (a->t.chest < 0) a->Problem(a->t.error);
  }
  for (int i = 0; i < 2; ++i) {
    if (a->t.legs[i] >= 0) a->legs[i].pts = ChainPoints(m, a->t.legs[i]);
    if (a->t.arms[i] >= 0) a->arms[i].pts = ChainPoints(m, a->t.arms[i]);
    a->legs[i].root = a->t.legs[i];
    a->arms[i].root = a->t.arms[i];
  }
  if (a->t.chest >= 0) {
    a->spine = LabelSpine(m, a->t);
    a->Problem(a->spine.error);
  }
  if (a->t.hips >= 0 && a->spine.head >= 0 && !a->legs[0].pts.empty() &&
      !a->legs[1].pts.empty()) {
    a->pose =
        ChoosePose(&a->m, motion, a->t.hips, a->spine.head,
                   a->legs[0].pts.back().point, a->legs[1].pts.back().point);
  }
}

// Stage 4: each chain's labels; chains whose names contradict an arm or a
// leg, animal limbs and a quadruped's front legs are refused.
void LabelLimbs(Analysis* a, const Motion* motion) {
  const Model& m = a->m;
  for (int i = 0; i < 2; ++i) {
    for (Limb* l : {&a->legs[i], &a->arms[i]}) {
      const bool arm = l == &a->arms[i];
      // An arm needs upper arm, forearm and hand (the clavicle may be
      // interpolated: CesiumMan's arms are three joints, no end site).
      if (l->pts.size() < (arm ? 3u : 2u)) continue;
      if (!arm && l->pts.size() < 4) {
        l->labels = LabelShortLeg(m, l->pts);
        const bool foot = l->labels.idx[2] >= 0;
        l->short_reason = "the leg '" + m.s->joints[l->root].name +
                          "' ends at the " + (foot ? "foot" : "shin") + " ('" +
                          PointName(*m.s, l->pts[LastLabel(l->labels)].point) +
                          "')";
        a->Problem(l->short_reason);
      } else {
        l->labels = LabelLimb(m, l->pts, arm ? LimbKind::kArm : LimbKind::kLeg,
                              arm ? a->t.chest : a->t.hips, a->pose.up);
      }
      l->usable = l->labels.idx[1] >= 0;
      l->name_side = NameSide(m, l->pts);
      const std::string& root = m.s->joints[l->root].name;
      if (l->usable && l->labels.name_total < 0) {
        a->Problem("the chain from '" + root + "' is named unlike " +
                   (arm ? "an arm" : "a leg"));
        l->usable = false;
      }
      for (const ChainPt& p : l->pts) {
        if (l->usable && !p.site && m.names[p.point].animal) {
          const std::string why =
              "the chain from '" + root + "' is named like an animal's limb";
          a->Problem(why);
          if (a->not_humanoid.empty()) a->not_humanoid = why;
          l->usable = false;
        }
      }
    }
  }
  if (a->arms[0].usable && a->arms[1].usable && a->legs[0].usable &&
      a->legs[1].usable && !a->pose.rest_standing) {
    const std::string why = QuadrupedReason(m, a->t, a->arms, a->legs, motion);
    if (!why.empty()) {
      a->Problem("not a humanoid: " + why);
      a->not_humanoid = why;
      a->arms[0].usable = a->arms[1].usable = false;
    }
  }
}

// Stage 5: which leg and which arm is the left one.
void DecideSides(Analysis* a, const Motion* motion) {
  const Model& m = a->m;
  Vec left = Vec::Zero();
  bool geometry = false;
  if (a->t.hips >= 0) {
    const Vec fwd = FacingDirection(m, a->legs, a->pose.up, motion);
    if (fwd.norm() > 0.5 && a->pose.standing) {
      left = a->pose.up.cross(fwd).normalized();
      geometry = true;
    }
  }
  double leg_scale = 0;
  for (Limb* l : {&a->legs[0], &a->legs[1], &a->arms[0], &a->arms[1]}) {
    if (!l->usable) continue;
    const bool arm = l == &a->arms[0] || l == &a->arms[1];
    double lat = 0;
    int n = 0;
    for (int k = arm ? 1 : 0; k < (arm ? 4 : 3); ++k) {
      if (l->labels.idx[k] < 0) continue;  // a short leg's foot
      lat +=
          (m.pos(l->pts[l->labels.idx[k]].point) - m.pos(a->t.hips)).dot(left);
      ++n;
    }
    l->lateral = n > 0 ? lat / n : 0;
    if (!arm) {
      // Thigh to ankle; a leg ending at the shin: twice the thigh.
      const int ankle = l->labels.idx[2];
      leg_scale += ankle >= 0 ? Dist(m, l->pts[l->labels.idx[0]].point,
                                     l->pts[ankle].point)
                              : 2 * Dist(m, l->pts[l->labels.idx[0]].point,
                                         l->pts[l->labels.idx[1]].point);
    }
  }
  std::string error;
  if (a->legs[0].usable && a->legs[1].usable) {
    a->legs_sided = AssignSides(m, a->legs, "legs", geometry, 0.05 * leg_scale,
                                &a->check, &error);
    if (!a->legs_sided) a->Problem(error);
  }
  if (a->arms[0].usable && a->arms[1].usable) {
    a->arms_sided = AssignSides(m, a->arms, "arms", geometry, 0.05 * leg_scale,
                                &a->check, &error);
    if (!a->arms_sided) a->Problem(error);
  }
  // A lone leg or arm: its names or the pose say which side it is on.
  for (Limb* pair : {a->legs, a->arms}) {
    for (int i = 0; i < 2; ++i) {
      if (!pair[i].usable || pair[1 - i].usable) continue;
      if (pair[i].name_side == Side::kRight ||
          (pair[i].name_side == Side::kNone && geometry &&
           pair[i].lateral < 0)) {
        std::swap(pair[0], pair[1]);
      }
      (pair == a->legs ? a->legs_sided : a->arms_sided) = true;
      break;
    }
  }
}

// Stage 6: the parts found, each with its method and confidence.
SkeletonMapping FillParts(Analysis* a) {
  using namespace skeleton_names;
  const Model& m = a->m;
  SkeletonMapping map;
  map.num_joints = m.nj;
  if (a->t.hips >= 0) {
    const bool named = m.names[a->t.hips].role[kRolePelvis] > 0;
    SetPart(&map, P::kPelvis, a->t.hips, named ? "name" : "topology",
            named ? 1.0 : 0.8);
  }
  const SpineLabels& spine = a->spine;
  const int ns = static_cast<int>(spine.spine.size());
  static const BodyPart kSpines[3][3] = {
      {P::kSpineUpper},
      {P::kSpineLower, P::kSpineUpper},
      {P::kSpineLower, P::kSpineMid, P::kSpineUpper}};
  for (int i = 0; i < ns; ++i) {
    const bool named = spine.spine_named[i];
    SetPart(&map, kSpines[ns - 1][i], spine.spine[i],
            named ? "name" : "topology", named ? 1.0 : 0.8);
  }
  if (spine.neck >= 0) {
    SetPart(&map, P::kNeck, spine.neck, spine.neck_named ? "name" : "topology",
            spine.neck_named ? 1.0 : 0.8);
  }
  if (spine.head >= 0) {
    const bool site = spine.head >= m.nj;
    SetPart(&map, P::kHead, spine.head, spine.head_named ? "name" : "topology",
            spine.head_named ? 1.0
            : site           ? 0.75
                             : 0.8);
    if (site) {
      a->check.warnings.push_back(
          "no head joint: the head is the end site of '" +
          PointName(*m.s, spine.head) + "'");
    }
  }
  auto fill_limb = [&](const Limb& l, const BodyPart(&parts)[4], bool arm) {
    if (!l.usable) return;
    for (int k = 0; k < 4; ++k) {
      if (l.labels.idx[k] < 0) continue;
      const ChainPt& p = l.pts[l.labels.idx[k]];
      if (l.labels.named[k] && !l.by_geometry) {
        const float say = m.names[p.point].role[static_cast<Role>(
            arm ? kRoleClavicle + k : kRoleThigh + k)];
        SetPart(&map, parts[k], p.point, "name",
                PartScoreForMethod("name", say < 0.9f));
      } else if (p.site) {
        SetPart(&map, parts[k], p.point, "topology", 0.75);
      } else if (l.by_geometry || (arm && k == 0)) {
        SetPart(&map, parts[k], p.point, "geometry",
                PartScoreForMethod("geometry", false));
      } else {
        SetPart(&map, parts[k], p.point, "topology",
                PartScoreForMethod("topology", false));
      }
    }
  };
  if (a->legs_sided) {
    fill_limb(a->legs[0], kLegParts[0], false);
    fill_limb(a->legs[1], kLegParts[1], false);
  }
  if (a->arms_sided) {
    fill_limb(a->arms[0], kArmParts[0], true);
    fill_limb(a->arms[1], kArmParts[1], true);
  }
  return map;
}

// Overrides win over everything they name; a joint they take is released
// by any other part that had it, with a warning.
void ApplyOverrides(const std::vector<std::pair<BodyPart, int>>& overrides,
                    const Skeleton& skeleton, SkeletonMapping* map) {
  for (const auto& [part, j] : overrides) {
    for (BodyPart other : AllBodyParts()) {
      PartSource& o = map->parts[PartIndex(other)];
      if (other != part && (o.joint == j || o.blend_joint == j) &&
          o.method != "override") {
        map->warnings.push_back(std::string(BodyPartName(other)) + " gave '" +
                                skeleton.joints[j].name +
                                "' up to the override of " +
                                std::string(BodyPartName(part)));
        o = PartSource();
      }
    }
    SetPart(map, part, j, "override", 1.0);
  }
}

// The parts that may be interpolated, when missing, between their mapped
// neighbours.
void InterpolateMissing(SkeletonMapping* map) {
  Interpolate(map, P::kSpineLower, P::kPelvis, P::kSpineUpper);
  if (map->parts[PartIndex(P::kSpineLower)].blend_joint >= 0) {
    Interpolate(map, P::kSpineMid, P::kPelvis, P::kSpineUpper);
  } else {
    Interpolate(map, P::kSpineMid, P::kSpineLower, P::kSpineUpper);
  }
  Interpolate(map, P::kNeck, P::kSpineUpper, P::kHead);
  Interpolate(map, P::kClavicleL, P::kSpineUpper, P::kUpperArmL);
  Interpolate(map, P::kClavicleR, P::kSpineUpper, P::kUpperArmR);
}

// "missing parts a, b, c".
std::string MissingPartsText(const SkeletonMapping& map) {
  std::string missing;
  for (BodyPart part : AllBodyParts()) {
    if (map.parts[PartIndex(part)].joint < 0) {
      missing +=
          (missing.empty() ? "" : ", ") + std::string(BodyPartName(part));
    }
  }
  return "missing parts " + missing;
}

Status MissingPartsError(const SkeletonMapping& map,
                         const std::vector<std::string>& problems) {
  std::string why;
  for (const std::string& p : problems) why += "; " + p;
  int mapped = 0;
  for (const PartSource& p : map.parts) mapped += p.joint >= 0;
  const std::string has = mapped > 0
                              ? "; " + std::to_string(mapped) + " of " +
                                    std::to_string(kNumBodyParts) +
                                    " parts map (mocapdb inspect shows them)"
                              : "";
  return InvalidArgument("cannot map the skeleton onto the canonical body: " +
                         MissingPartsText(map) + why + has +
                         " (map them with --skeleton-map FILE.json)");
}

// Each missing part with why: "foot_l (the leg 'UpperLeg.L' ends at the
// shin ('LowerLeg.L'))" from its leg; else the first problem found.
std::vector<std::string> MissingParts(
    const SkeletonMapping& map, const Limb* legs,
    const std::vector<std::string>& problems) {
  std::vector<std::string> out;
  for (BodyPart part : AllBodyParts()) {
    if (map.parts[PartIndex(part)].joint >= 0) continue;
    std::string why = problems.empty() ? "" : problems.front();
    for (int s = 0; s < 2; ++s)
      for (int k = 0; k < 4; ++k)
        if (kLegParts[s][k] == part && !legs[s].short_reason.empty())
          why = legs[s].short_reason;
    out.push_back(std::string(BodyPartName(part)) +
                  (why.empty() ? "" : " (" + why + ")"));
  }
  return out;
}

}  // namespace

bool SkeletonMapping::complete() const {
  for (const PartSource& p : parts) {
    if (p.joint < 0) return false;
  }
  return true;
}

std::string PointName(const Skeleton& skeleton, int point) {
  if (point < 0) return "-";
  if (point < skeleton.num_joints()) return skeleton.joints[point].name;
  const int e = point - skeleton.num_joints();
  if (e >= static_cast<int>(skeleton.end_sites.size())) return "?";
  return skeleton.joints[skeleton.end_sites[e].parent].name + " (end site)";
}

Result<SkeletonMapOverride> ParseSkeletonMap(const std::string& text,
                                             const std::string& source) {
  nlohmann::json j;
  // JSON objects may repeat a key (the last wins); a map file must not.
  std::string duplicate;
  std::set<std::string> top_keys;
  const nlohmann::json::parser_callback_t note_keys =
      [&](int depth, nlohmann::json::parse_event_t event, nlohmann::json& key) {
        if (event == nlohmann::json::parse_event_t::key && depth == 1 &&
            key.is_string() &&
            !top_keys.insert(key.get<std::string>()).second &&
            duplicate.empty()) {
          duplicate = key.get<std::string>();
        }
        return true;
      };
  try {
    j = nlohmann::json::parse(text, note_keys);
  } catch (const nlohmann::json::parse_error& e) {
    return ParseError(source + ": malformed JSON: " + e.what());
  }
  if (!duplicate.empty()) {
    return ParseError(source + ": part '" + duplicate + "' is given twice");
  }
  if (!j.is_object()) {
    return ParseError(source +
                      ": a skeleton map is a JSON object of part -> joint "
                      "name, e.g. {\"hand_l\": \"LeftWrist\"}");
  }
  SkeletonMapOverride out;
  out.source = source;
  for (auto it = j.begin(); it != j.end(); ++it) {
    const std::optional<BodyPart> part = ParseBodyPart(it.key());
    if (!part) {
      std::string names;
      for (BodyPart p : AllBodyParts()) {
        names += (names.empty() ? "" : ", ") + std::string(BodyPartName(p));
      }
      return ParseError(source + ": unknown part '" + it.key() +
                        "' (parts: " + names + ")");
    }
    if (!it.value().is_string()) {
      return ParseError(source + ": part '" + it.key() +
                        "' must name a joint as a string");
    }
    out.parts.push_back({*part, it.value().get<std::string>()});
  }
  return out;
}

Result<SkeletonMapOverride> ReadSkeletonMapFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return IoError(path + ": cannot open the skeleton map");
  std::stringstream buf;
  buf << in.rdbuf();
  return ParseSkeletonMap(buf.str(), path);
}

Result<SkeletonMapping> MapSkeleton(const Motion& motion, MapOptions options) {
  options.motion = &motion;
  return MapSkeleton(motion.skeleton, options);
}

Result<SkeletonMapping> MapSkeleton(const Skeleton& skeleton,
                                    const MapOptions& options) {
  if (skeleton.num_joints() == 0) {
    return InvalidArgument("cannot map a skeleton without joints");
  }
  Result<std::vector<std::pair<BodyPart, int>>> overrides =
      ResolveOverrides(skeleton, options.override_map);
  if (!overrides.ok()) return overrides.status();
  const Motion* motion = options.motion;
  if (motion != nullptr && motion->num_joints() != skeleton.num_joints()) {
    motion = nullptr;  // not this skeleton's frames
  }
  int pelvis_override = -1;
  for (const auto& [part, j] : *overrides) {
    if (part == P::kPelvis) pelvis_override = j;
  }

  Analysis a;
  a.m = BuildModel(skeleton);
  FindStructure(&a, pelvis_override, motion);
  LabelLimbs(&a, motion);
  DecideSides(&a, motion);
  SkeletonMapping map = FillParts(&a);
  ApplyOverrides(*overrides, skeleton, &map);
  InterpolateMissing(&map);
  if (!a.not_humanoid.empty()) {
    return InvalidArgument(
        "cannot map the skeleton onto the canonical body: not a humanoid: " +
        a.not_humanoid + "; " + MissingPartsText(map));
  }
  if (!map.complete() && !options.allow_partial)
    return MissingPartsError(map, a.problems);
  if (map.complete()) {
    for (const std::string& p : a.problems) a.check.Fail(p);
  } else {
    map.missing = MissingParts(map, a.legs, a.problems);
    for (const std::string& p : a.problems)
      a.check.warnings.push_back("partial mapping: " + p);
  }
  map.skipped = SkippedJoints(a.m, a.t, a.spine, a.legs, a.arms, map);
  FinishMapping(a.m, a.pose, motion, &a.check, &map);
  return map;
}

}  // namespace mocapdb

namespace mocapdb {

std::array<Eigen::Vector3d, kNumBodyParts> PartPositions(
    const SkeletonMapping& mapping, const Eigen::Vector3d* points) {
  std::array<Eigen::Vector3d, kNumBodyParts> out;
  for (int i = 0; i < kNumBodyParts; ++i) {
    const PartSource& s = mapping.parts[i];
    if (s.joint < 0) {
      out[i].setZero();
    } else if (s.blend_joint >= 0) {
      out[i] =
          (1 - s.blend) * points[s.joint] + s.blend * points[s.blend_joint];
    } else {
      out[i] = points[s.joint];
    }
  }
  return out;
}

std::vector<std::array<Eigen::Vector3d, kNumBodyParts>> ComputePartPositions(
    const Motion& motion, const SkeletonMapping& mapping) {
  const GlobalPositions gp = ComputeGlobalPositions(motion, true);
  std::vector<std::array<Eigen::Vector3d, kNumBodyParts>> out(
      motion.num_frames);
  for (int f = 0; f < motion.num_frames; ++f) {
    out[f] = PartPositions(
        mapping, &gp.xyz[static_cast<std::size_t>(f) * gp.points_per_frame]);
  }
  return out;
}

}  // namespace mocapdb
