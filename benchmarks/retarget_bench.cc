// Retargeting quality on the synth conventions: the same synth motion is
// generated on every convention `mocapdb synth --skeleton` knows; for each
// ordered pair (A, B) the take on A is retargeted onto B's skeleton and
// compared with the take generated on B directly (mean world distance of
// the 22 canonical parts, per cent of B's leg length, thigh + shin). Also
// the identity (A onto A's own skeleton, mm), the round trip A -> B -> A
// (% of A's leg) and foot slide and height in contact before and after.
//
//   retarget_bench [--seconds S] [--seed N] [--out FILE.md]
//   retarget_bench --parts A B   (per part errors of one pair, both runs)
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "benchmarks/bench_util.h"
#include "engine/motion/forward_kinematics.h"
#include "engine/motion/retarget.h"
#include "indexer/synth.h"

using namespace mocapdb;

namespace {

struct Args {
  double seconds = 6;
  int seed = 7;
  std::string out = "benchmarks/results/retarget.md";
  std::string command;
  std::string part_a, part_b;  // --parts: one pair in detail
};

bool ParseArgs(int argc, char** argv, Args* a) {
  a->command = "retarget_bench";
  for (int i = 1; i < argc; ++i) {
    const std::string k = argv[i];
    a->command.append(" ").append(k);
    if (k == "--seconds") {
      a->seconds = bench::ToReal(k, bench::NextArg(argc, argv, &i));
      a->command.append(" ").append(argv[i]);
    } else if (k == "--seed") {
      a->seed =
          static_cast<int>(bench::ToInteger(k, bench::NextArg(argc, argv, &i)));
      a->command.append(" ").append(argv[i]);
    } else if (k == "--parts") {
      a->part_a = bench::NextArg(argc, argv, &i);
      a->part_b = bench::NextArg(argc, argv, &i);
    } else if (k == "--out") {
      a->out = bench::NextArg(argc, argv, &i);
      a->command.append(" ").append(a->out);
    } else {
      std::fprintf(stderr,
                   "usage: retarget_bench [--seconds S] [--seed N] "
                   "[--out FILE.md] [--parts A B]\n");
      return false;
    }
  }
  return true;
}

struct Convention {
  std::string name;
  std::vector<Motion> takes;  // one per content
  RetargetRig rig;
};

std::string Fixed(double v, int digits) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

// Per part: mean world distance of motion a against b on the rig, in leg
// lengths of the rig (MeanPartDistance part by part).
std::array<double, kNumBodyParts> PartErrors(const Motion& a, const Motion& b,
                                             const RetargetRig& rig) {
  const auto xa = ComputePartPositions(a, rig.mapping);
  const auto xb = ComputePartPositions(b, rig.mapping);
  std::array<double, kNumBodyParts> e{};
  const std::size_t n = std::min(xa.size(), xb.size());
  for (std::size_t f = 0; f < n; ++f) {
    for (int p = 0; p < kNumBodyParts; ++p)
      e[p] += (xa[f][p] - xb[f][p]).norm() / (n * rig.leg_units);
  }
  return e;
}

// Per joint of a motion pair on one skeleton: mean world position distance
// (leg lengths of the rig) and mean world rotation difference (degrees).
void JointErrors(const Motion& a, const Motion& b, const RetargetRig& rig,
                 std::vector<double>* pos, std::vector<double>* deg,
                 double weight) {
  const int nj = a.num_joints(), n = std::min(a.num_frames, b.num_frames);
  pos->resize(nj, 0);
  deg->resize(nj, 0);
  std::vector<Eigen::Vector3d> pa(nj), pb(nj);
  std::vector<Eigen::Quaterniond> ga(nj), gb(nj);
  for (int f = 0; f < n; ++f) {
    ForwardKinematicsFrame(a.skeleton, &a.rotations[a.index(f, 0)],
                           &a.translations[a.index(f, 0)], pa.data(),
                           ga.data());
    ForwardKinematicsFrame(b.skeleton, &b.rotations[b.index(f, 0)],
                           &b.translations[b.index(f, 0)], pb.data(),
                           gb.data());
    for (int j = 0; j < nj; ++j) {
      (*pos)[j] += weight * (pa[j] - pb[j]).norm() / (n * rig.leg_units);
      (*deg)[j] += weight * ga[j].angularDistance(gb[j]) * 180 / M_PI / n;
    }
  }
}

}  // namespace

// The per part table of one pair: A -> B against B direct and A -> B -> A
// against A, feet off and on, % of the leg (mean over the takes).
int PrintPartTable(const std::vector<Convention>& conv, const Args& args) {
  const auto find = [&](const std::string& name) {
    for (std::size_t i = 0; i < conv.size(); ++i) {
      if (conv[i].name == name) return static_cast<int>(i);
    }
    return -1;
  };
  const int a = find(args.part_a), b = find(args.part_b);
  if (a < 0 || b < 0) {
    std::fprintf(stderr, "--parts: unknown convention\n");
    return 2;
  }
  RetargetOptions off;
  off.plant_feet = off.match_ground = false;
  std::array<std::array<double, kNumBodyParts>, 4> e{};
  std::vector<double> jpos, jdeg, tpos, tdeg;  // feet off
  for (int run = 0; run < 2; ++run) {
    const RetargetOptions o = run == 0 ? off : RetargetOptions{};
    for (std::size_t t = 0; t < conv[a].takes.size(); ++t) {
      Result<Motion> out =
          Retarget(conv[a].takes[t], conv[a].rig, conv[b].rig, o);
      if (!out.ok()) return 1;
      Result<Motion> back = Retarget(*out, conv[b].rig, conv[a].rig, o);
      if (!back.ok()) return 1;
      const auto pe = PartErrors(*out, conv[b].takes[t], conv[b].rig);
      if (run == 0) {
        const double w = 1.0 / conv[a].takes.size();
        JointErrors(*out, conv[b].takes[t], conv[b].rig, &jpos, &jdeg, w);
        JointErrors(*back, conv[a].takes[t], conv[a].rig, &tpos, &tdeg, w);
      }
      const auto te = PartErrors(*back, conv[a].takes[t], conv[a].rig);
      for (int p = 0; p < kNumBodyParts; ++p) {
        e[run][p] += 100 * pe[p] / conv[a].takes.size();
        e[2 + run][p] += 100 * te[p] / conv[a].takes.size();
      }
    }
  }
  std::printf(
      "%s -> %s, %% of the leg\n| part | A->B off | A->B on | "
      "A->B->A off | A->B->A on |\n|---|---|---|---|---|\n",
      args.part_a.c_str(), args.part_b.c_str());
  std::array<double, 4> mean{};
  for (int p = 0; p < kNumBodyParts; ++p) {
    std::printf("| %s |", std::string(BodyPartName(PartAt(p))).c_str());
    for (int c = 0; c < 4; ++c) {
      std::printf(" %.2f |", e[c][p]);
      mean[c] += e[c][p] / kNumBodyParts;
    }
    std::printf("\n");
  }
  std::printf("| mean | %.2f | %.2f | %.2f | %.2f |\n", mean[0], mean[1],
              mean[2], mean[3]);
  const auto joints = [](const Skeleton& s, const std::vector<double>& pos,
                         const std::vector<double>& deg, const char* what) {
    std::printf("\n%s, feet off, per joint: | joint | %% leg | deg |\n", what);
    for (int j = 0; j < s.num_joints(); ++j) {
      std::printf("| %s | %.2f | %.2f |\n", s.joints[j].name.c_str(),
                  100 * pos[j], deg[j]);
    }
  };
  joints(conv[b].rig.skeleton, jpos, jdeg, "A -> B against B direct");
  joints(conv[a].rig.skeleton, tpos, tdeg, "A -> B -> A against A");
  return 0;
}

// Every ordered pair under one set of options.
struct Tables {
  std::vector<std::vector<double>> pair, trip;
  std::vector<double> identity_mm;
  double worst_pair = 0, worst_trip = 0, worst_identity = 0;
  double mean_pair = 0, mean_trip = 0;
  int pairs_within = 0, trips_within = 0;
  std::string worst_pair_name, worst_trip_name;
  FootFigures src_feet, out_feet, direct_feet;
  int feet_n = 0;
  double gap_out = 0, gap_direct = 0, excess_out = 0, excess_direct = 0;
  bool ok = true;
};

Tables RunPairs(const std::vector<Convention>& conv,
                const RetargetOptions& options) {
  Tables tb;
  const int n = static_cast<int>(conv.size());
  tb.pair.assign(n, std::vector<double>(n, 0));
  tb.trip.assign(n, std::vector<double>(n, 0));
  tb.identity_mm.assign(n, 0);
  auto& pair = tb.pair;
  auto& trip = tb.trip;
  auto& identity_mm = tb.identity_mm;
  FootFigures& src_feet = tb.src_feet;
  FootFigures& out_feet = tb.out_feet;
  FootFigures& direct_feet = tb.direct_feet;
  int& feet_n = tb.feet_n;
  for (int a = 0; a < n; ++a) {
    for (int b = 0; b < n; ++b) {
      double sum = 0, sum_trip = 0;
      for (std::size_t t = 0; t < conv[a].takes.size(); ++t) {
        RetargetReport report;
        Result<Motion> out = Retarget(conv[a].takes[t], conv[a].rig,
                                      conv[b].rig, options, &report);
        if (!out.ok()) {
          std::fprintf(stderr, "%s -> %s: %s\n", conv[a].name.c_str(),
                       conv[b].name.c_str(), out.status().message().c_str());
          {
            tb.ok = false;
            return tb;
          }
        }
        sum += MeanPartDistance(*out, conv[b].takes[t], conv[b].rig);
        Result<Motion> back = Retarget(*out, conv[b].rig, conv[a].rig, options);
        if (!back.ok()) {
          tb.ok = false;
          return tb;
        }
        sum_trip += MeanPartDistance(*back, conv[a].takes[t], conv[a].rig);
        if (a == b) {
          // The identity in the skeleton's units (cm for most, CMU's own).
          const double mm =
              MeanPartDistance(*out, conv[a].takes[t], conv[a].rig) *
              conv[a].rig.leg_units * conv[a].rig.mapping.units_to_m * 1000;
          identity_mm[a] = std::max(identity_mm[a], mm);
        }
        src_feet.slide += report.source.slide;
        src_feet.height += report.source.height;
        out_feet.slide += report.output.slide;
        out_feet.height += report.output.height;
        const FootFigures direct =
            MeasureFeet(conv[b].takes[t], conv[b].rig,
                        FootContacts(conv[a].takes[t], conv[a].rig));
        direct_feet.slide += direct.slide;
        direct_feet.height += direct.height;
        // Per pair: how far each B motion's soles are from A's, and how much
        // more it slides than A.
        tb.gap_out += std::abs(report.output.height - report.source.height);
        tb.gap_direct += std::abs(direct.height - report.source.height);
        tb.excess_out +=
            std::max(0.0, report.output.slide - report.source.slide);
        tb.excess_direct += std::max(0.0, direct.slide - report.source.slide);
        ++feet_n;
      }
      const double k = conv[a].takes.size();
      pair[a][b] = 100 * sum / k;
      trip[a][b] = 100 * sum_trip / k;
      if (pair[a][b] > tb.worst_pair) {
        tb.worst_pair = pair[a][b];
        tb.worst_pair_name = conv[a].name;
        tb.worst_pair_name.append(" -> ").append(conv[b].name);
      }
      if (trip[a][b] > tb.worst_trip) {
        tb.worst_trip = trip[a][b];
        tb.worst_trip_name = conv[a].name;
        tb.worst_trip_name.append(" -> ").append(conv[b].name).append(" -> ");
        tb.worst_trip_name.append(conv[a].name);
      }
    }
    tb.worst_identity = std::max(tb.worst_identity, identity_mm[a]);
  }
  for (int a = 0; a < n; ++a)
    for (int b = 0; b < n; ++b) {
      tb.mean_pair += pair[a][b] / (n * n);
      tb.mean_trip += trip[a][b] / (n * n);
    }
  for (int a = 0; a < n; ++a)
    for (int b = 0; b < n; ++b) {
      tb.pairs_within += pair[a][b] <= 3 ? 1 : 0;
      tb.trips_within += trip[a][b] <= 1 ? 1 : 0;
    }
  return tb;
}

int main(int argc, char** argv) {
  Args args;
  if (!ParseArgs(argc, argv, &args)) return 2;
  const auto t0 = bench::Clock::now();
  std::vector<Convention> conv;
  for (const SynthSkeletonInfo& info : SynthSkeletons()) {
    Convention c;
    c.name = info.name;
    int i = 0;
    for (const std::string& content : SynthContents()) {
      Result<Motion> m = SynthesizeTake(content, "normal", args.seconds, 30,
                                        args.seed + i++, info.name);
      if (!m.ok()) {
        std::fprintf(stderr, "synth %s: %s\n", info.name.c_str(),
                     m.status().message().c_str());
        return 1;
      }
      c.takes.push_back(std::move(*m));
    }
    Result<RetargetRig> rig = MakeRetargetRig(c.takes[0], info.name);
    if (!rig.ok()) {
      std::fprintf(stderr, "%s\n", rig.status().message().c_str());
      return 1;
    }
    c.rig = std::move(*rig);
    conv.push_back(std::move(c));
  }
  if (!args.part_a.empty()) return PrintPartTable(conv, args);
  RetargetOptions off;
  off.plant_feet = off.match_ground = false;
  const Tables bare = RunPairs(conv, off);
  const Tables feet = RunPairs(conv, RetargetOptions{});
  RetargetOptions no_ik;
  no_ik.plant_feet = false;
  const Tables lift = RunPairs(conv, no_ik);
  if (!bare.ok || !feet.ok || !lift.ok) return 1;
  const int n = static_cast<int>(conv.size());
  const double seconds = bench::Since(t0);

  std::ostringstream md;
  md << "# Retargeting onto the synth conventions\n\n"
     << "Command (from the repository root, Release build):\n\n```\n"
     << "./build/benchmarks/" << args.command << "\n```\n\n"
     << "The same synth motion (" << SynthContents().size()
     << " takes, one per content, " << Fixed(args.seconds, 1)
     << " s at 30 fps, seed " << args.seed << "+i) generated on each of the "
     << n
     << " conventions; each ordered pair retargets the take on A onto B's "
        "skeleton and compares it with the take generated on B directly. "
        "Figures: mean world distance of the 22 canonical parts, per cent "
        "of the target's leg (thigh + shin bones). Three runs: the default "
        "(the body lifted so that B's soles stand where A's stand, as the "
        "generator stands every convention on its soles, and foot-contact "
        "IK), the lift without the IK, and the transfer alone (`--no-feet`: "
        "the hips placed by scale, so B's soles float or sink by how much "
        "higher its ankles stand above them than A's; that, a constant per "
        "take, is all that run's difference). Run time "
     << Fixed(seconds, 1) << " s.\n\n"
     << "| figure | feet off (--no-feet) | lift, no IK | default | bound "
        "|\n|---|---|---|---|---|\n";
  const auto row = [&](const std::string& what, const std::string& a,
                       const std::string& b, const char* bound) {
    md << "| " << what << " | " << a << " | " << b << " | " << bound << " |\n";
  };
  const auto row3 = [&](const std::string& what, const std::string& a,
                        const std::string& b, const std::string& c,
                        const char* bound) {
    row(what, a, b + " | " + c, bound);
  };
  const auto three = [&](auto f) {
    return std::array<std::string, 3>{f(bare), f(lift), f(feet)};
  };
  const auto put = [&](const std::string& what,
                       const std::array<std::string, 3>& v, const char* bound) {
    row3(what, v[0], v[1], v[2], bound);
  };
  put("A -> B against B direct, mean of " + std::to_string(n * n) + " pairs",
      three([](const Tables& t) { return Fixed(t.mean_pair, 2) + " %"; }), "");
  put("A -> B, pairs within 3 %",
      three([](const Tables& t) { return std::to_string(t.pairs_within); }),
      std::to_string(n * n).c_str());
  put("A -> B, worst pair", three([](const Tables& t) {
        return Fixed(t.worst_pair, 2) + " % (" + t.worst_pair_name + ")";
      }),
      "3 %");
  put("A -> A (the identity), worst convention",
      three([](const Tables& t) { return Fixed(t.worst_identity, 6) + " mm"; }),
      "0.1 mm");
  put("A -> B -> A, mean",
      three([](const Tables& t) { return Fixed(t.mean_trip, 3) + " %"; }), "");
  put("A -> B -> A, within 1 %",
      three([](const Tables& t) { return std::to_string(t.trips_within); }),
      std::to_string(n * n).c_str());
  put("A -> B -> A, worst", three([](const Tables& t) {
        return Fixed(t.worst_trip, 3) + " % (" + t.worst_trip_name + ")";
      }),
      "1 %");
  md << "\nFoot contact (the source's contacts; leg lengths of the skeleton "
        "measured, mean over all pairs and takes): ankle slide in contact "
        "and the sole's mean height above the ground in contact.\n\n"
     << "| motion | slide (leg/s), feet off | feet on | sole height (leg), "
        "feet off | feet on |\n|---|---|---|---|---|\n";
  const auto feet_row = [&](const char* what, const FootFigures& a,
                            const FootFigures& b, int na, int nb) {
    md << "| " << what << " | " << Fixed(a.slide / na, 4) << " | "
       << Fixed(b.slide / nb, 4) << " | " << Fixed(a.height / na, 4) << " | "
       << Fixed(b.height / nb, 4) << " |\n";
  };
  feet_row("source (on A)", bare.src_feet, feet.src_feet, bare.feet_n,
           feet.feet_n);
  feet_row("retargeted (on B)", bare.out_feet, feet.out_feet, bare.feet_n,
           feet.feet_n);
  feet_row("generated on B directly", bare.direct_feet, feet.direct_feet,
           bare.feet_n, feet.feet_n);
  md << "\nPer pair (mean over pairs and takes): the sole height's distance "
        "from the source's, and the slide beyond the source's.\n\n"
     << "| B motion | sole gap (leg), feet off | feet on | extra slide "
        "(leg/s), feet off | feet on |\n|---|---|---|---|---|\n"
     << "| retargeted | " << Fixed(bare.gap_out / bare.feet_n, 4) << " | "
     << Fixed(feet.gap_out / feet.feet_n, 4) << " | "
     << Fixed(bare.excess_out / bare.feet_n, 4) << " | "
     << Fixed(feet.excess_out / feet.feet_n, 4) << " |\n"
     << "| generated on B directly | "
     << Fixed(bare.gap_direct / bare.feet_n, 4) << " | "
     << Fixed(feet.gap_direct / feet.feet_n, 4) << " | "
     << Fixed(bare.excess_direct / bare.feet_n, 4) << " | "
     << Fixed(feet.excess_direct / feet.feet_n, 4) << " |\n\n";
  const auto table = [&](const char* title,
                         const std::vector<std::vector<double>>& v,
                         int digits) {
    md << "### " << title << "\n\n| A \\ B |";
    for (const Convention& c : conv) md << " " << c.name << " |";
    md << "\n|---|";
    for (int b = 0; b < n; ++b) md << "---|";
    md << "\n";
    for (int a = 0; a < n; ++a) {
      md << "| " << conv[a].name << " |";
      for (int b = 0; b < n; ++b) md << " " << Fixed(v[a][b], digits) << " |";
      md << "\n";
    }
    md << "\n";
  };
  table("A -> B against B generated directly, feet off (% of B's leg)",
        bare.pair, 2);
  table("A -> B against B generated directly, default (% of B's leg)",
        feet.pair, 2);
  table("A -> B -> A against A, default (% of A's leg)", feet.trip, 3);
  std::fputs(md.str().c_str(), stdout);
  std::ofstream f(args.out);
  f << md.str();
  if (!f) {
    std::fprintf(stderr, "cannot write %s\n", args.out.c_str());
    return 1;
  }
  return feet.worst_pair <= 3 && feet.worst_trip <= 1 &&
                 feet.worst_identity <= 0.1
             ? 0
             : 1;
}
