#include "server/perception/image_util.h"

#include "gtest/gtest.h"
#include "opencv2/imgproc.hpp"

namespace tether::perception {
namespace {

// A checkerboard is sharp; the same board blurred is not, by the enrollment
// check's measure (at least 20 needed).
TEST(SharpnessTest, BlurLowersIt) {
  cv::Mat board(200, 200, CV_8UC3);
  for (int r = 0; r < board.rows; ++r) {
    for (int c = 0; c < board.cols; ++c) {
      const uchar v = ((r / 10 + c / 10) % 2) ? 220 : 30;
      board.at<cv::Vec3b>(r, c) = cv::Vec3b(v, v, v);
    }
  }
  cv::Mat blurred;
  cv::GaussianBlur(board, blurred, cv::Size(0, 0), 8.0);
  const cv::Rect2f box(20, 20, 160, 160);
  const double sharp = Sharpness(board, box);
  const double soft = Sharpness(blurred, box);
  EXPECT_GT(sharp, 1000.0);
  EXPECT_LT(soft, 20.0);
  // A box outside the image is empty: 0, not a crash.
  EXPECT_EQ(Sharpness(board, cv::Rect2f(500, 500, 10, 10)), 0.0);
}

}  // namespace
}  // namespace tether::perception
