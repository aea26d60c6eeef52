// Retargeting quality on the synth conventions: the same synth motion is
// generated on every convention `mocapdb synth --skeleton` knows; for each
// ordered pair (A, B) the take on A is retargeted onto B's skeleton and
// compared with the take generated on B directly (mean world distance of
// the 22 canonical parts, per cent of B's leg length, thigh + shin). Also
// the identity (A onto A's own skeleton, mm), the round trip A -> B -> A
// (% of A's leg) and foot slide and height in contact before and after.
//
//   retarget_bench [--seconds S] [--seed N] [--no-feet] [--out FILE.md]
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "benchmarks/bench_util.h"
#include "engine/motion/retarget.h"
#include "indexer/synth.h"

using namespace mocapdb;

namespace {

struct Args {
  double seconds = 6;
  int seed = 7;
  bool feet = true;
  std::string out = "benchmarks/results/retarget.md";
  std::string command;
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
    } else if (k == "--no-feet") {
      a->feet = false;
    } else if (k == "--out") {
      a->out = bench::NextArg(argc, argv, &i);
      a->command.append(" ").append(a->out);
    } else {
      std::fprintf(stderr,
                   "usage: retarget_bench [--seconds S] [--seed N] "
                   "[--no-feet] [--out FILE.md]\n");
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

}  // namespace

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
  RetargetOptions options;
  options.plant_feet = args.feet;
  options.match_ground = args.feet;
  const int n = static_cast<int>(conv.size());
  std::vector<std::vector<double>> pair(n, std::vector<double>(n, 0));
  std::vector<std::vector<double>> trip(n, std::vector<double>(n, 0));
  std::vector<double> identity_mm(n, 0);
  double worst_pair = 0, worst_trip = 0, worst_identity = 0;
  std::string worst_pair_name, worst_trip_name;
  FootFigures src_feet, out_feet, direct_feet;
  int feet_n = 0;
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
          return 1;
        }
        sum += MeanPartDistance(*out, conv[b].takes[t], conv[b].rig);
        Result<Motion> back = Retarget(*out, conv[b].rig, conv[a].rig, options);
        if (!back.ok()) return 1;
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
        ++feet_n;
      }
      const double k = conv[a].takes.size();
      pair[a][b] = 100 * sum / k;
      trip[a][b] = 100 * sum_trip / k;
      if (pair[a][b] > worst_pair) {
        worst_pair = pair[a][b];
        worst_pair_name = conv[a].name;
        worst_pair_name.append(" -> ").append(conv[b].name);
      }
      if (trip[a][b] > worst_trip) {
        worst_trip = trip[a][b];
        worst_trip_name = conv[a].name;
        worst_trip_name.append(" -> ").append(conv[b].name).append(" -> ");
        worst_trip_name.append(conv[a].name);
      }
    }
    worst_identity = std::max(worst_identity, identity_mm[a]);
  }
  double mean_pair = 0, mean_trip = 0;
  for (int a = 0; a < n; ++a)
    for (int b = 0; b < n; ++b) {
      mean_pair += pair[a][b] / (n * n);
      mean_trip += trip[a][b] / (n * n);
    }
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
        "of the target's leg (thigh + shin bones). Feet: "
     << (args.feet ? "planted (IK in contact) and grounded" : "off (--no-feet)")
     << ". Run time " << Fixed(seconds, 1) << " s.\n\n"
     << "| figure | value | bound |\n|---|---|---|\n"
     << "| A -> B against B direct, mean over pairs | " << Fixed(mean_pair, 2)
     << " % | |\n"
     << "| A -> B, worst pair (" << worst_pair_name << ") | "
     << Fixed(worst_pair, 2) << " % | 3 % |\n"
     << "| A -> A (the identity), worst convention | "
     << Fixed(worst_identity, 6) << " mm | 0.1 mm |\n"
     << "| A -> B -> A, mean over pairs | " << Fixed(mean_trip, 3) << " % | |\n"
     << "| A -> B -> A, worst (" << worst_trip_name << ") | "
     << Fixed(worst_trip, 3) << " % | 1 % |\n\n";
  md << "Foot contact (the source's contacts; leg lengths of the skeleton "
        "measured, mean over all pairs and takes): ankle slide in contact "
        "and the sole's mean height above the ground in contact.\n\n"
     << "| motion | slide (leg/s) | sole height (leg) |\n|---|---|---|\n"
     << "| source (on A) | " << Fixed(src_feet.slide / feet_n, 4) << " | "
     << Fixed(src_feet.height / feet_n, 4) << " |\n"
     << "| retargeted (on B) | " << Fixed(out_feet.slide / feet_n, 4) << " | "
     << Fixed(out_feet.height / feet_n, 4) << " |\n"
     << "| generated on B directly | " << Fixed(direct_feet.slide / feet_n, 4)
     << " | " << Fixed(direct_feet.height / feet_n, 4) << " |\n\n";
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
  table("A -> B against B generated directly (% of B's leg)", pair, 2);
  table("A -> B -> A against A (% of A's leg)", trip, 3);
  std::fputs(md.str().c_str(), stdout);
  std::ofstream f(args.out);
  f << md.str();
  if (!f) {
    std::fprintf(stderr, "cannot write %s\n", args.out.c_str());
    return 1;
  }
  return worst_pair <= 3 && worst_trip <= 1 && worst_identity <= 0.1 ? 0 : 1;
}
