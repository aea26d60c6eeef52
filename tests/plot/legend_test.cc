// The contact sheet's speed legend with long joint names (Mixamo's
// "mixamorig:LeftHand"): entries measured with the canvas' font never
// overlap each other or the plot's title, and stay on the sheet.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "engine/plot/canvas.h"
#include "indexer/synth_skeletons.h"
#include "query/browse.h"

namespace mocapdb {
namespace {

void ExpectNoOverlap(const std::vector<LegendBox>& boxes, double left,
                     double right, const std::vector<std::string>& labels) {
  ASSERT_EQ(boxes.size(), labels.size());
  for (std::size_t i = 0; i < boxes.size(); ++i) {
    const LegendBox& b = boxes[i];
    EXPECT_GE(b.x, left - 1e-9) << labels[i];
    EXPECT_LE(b.x + b.width, right + 1e-9) << labels[i];
    // Swatch, gap and the label as cairo measures it.
    EXPECT_GE(b.width, 36 + Canvas::TextWidth(labels[i], 13) - 1e-9);
    for (std::size_t j = i + 1; j < boxes.size(); ++j)
      EXPECT_FALSE(b.Overlaps(boxes[j])) << labels[i] << " / " << labels[j];
  }
}

TEST(Legend, MeasuredRowsWrapInsteadOfOverlapping) {
  const std::vector<std::string> labels = {
      "left hand (mixamorig:LeftHand)", "right hand (mixamorig:RightHand)",
      "left foot (mixamorig:LeftFoot)", "right foot (mixamorig:RightFoot)",
      "key-frame"};
  // The old layout gave each entry 130 px: these labels are wider.
  EXPECT_GT(Canvas::TextWidth(labels[0], 13), 130);
  const std::vector<LegendBox> boxes =
      LayoutLegendRows(labels, 13, 400, 1000, 50, 20);
  ExpectNoOverlap(boxes, 400, 1000, labels);
  EXPECT_EQ(boxes.front().y, 50);
  EXPECT_GT(boxes.back().y, 50);  // wrapped onto a second row
  // Rows are right-aligned: the last entry of each ends at `right`.
  EXPECT_NEAR(boxes.back().x + boxes.back().width, 1000, 1e-9);
  // One label wider than the whole row still gets a row of its own.
  const std::vector<LegendBox> one = LayoutLegendRows(
      {std::string(200, 'W'), "key-frame"}, 13, 400, 500, 0, 20);
  ASSERT_EQ(one.size(), 2u);
  EXPECT_FALSE(one[0].Overlaps(one[1]));
}

TEST(Legend, TheContactSheetLabelsMixamoJointsByBodyPart) {
  Result<Skeleton> mixamo = synth_skeletons::ConventionSkeleton("mixamo");
  ASSERT_TRUE(mixamo.ok()) << mixamo.status().message();
  const ContactSheetLegendLayout legend = LayoutContactSheetLegend(*mixamo);
  EXPECT_EQ(
      legend.labels,
      (std::vector<std::string>{
          "left hand (mixamorig:LeftHand)", "right hand (mixamorig:RightHand)",
          "left foot (mixamorig:LeftFoot)", "right foot (mixamorig:RightFoot)",
          "key-frame"}));
  // Between the title's end and the plot's right edge (90 px and 30 px in
  // from the sheet's sides).
  const double title_end =
      90 + Canvas::TextWidth("Hands and feet speed (ground truth)", 14, true);
  ExpectNoOverlap(legend.boxes, title_end + 30, kContactSheetWidth - 30,
                  legend.labels);
  EXPECT_GE(legend.rows, 1);
  EXPECT_NEAR(legend.boxes.back().y, (legend.rows - 1) * 20.0, 1e-9);
}

}  // namespace
}  // namespace mocapdb
