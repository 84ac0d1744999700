#include "server/perception/image_util.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "opencv2/imgproc.hpp"

namespace tether::perception {

absl::Status CheckBgrImage(const cv::Mat& image, const char* what) {
  if (image.empty()) return absl::InvalidArgumentError(absl::StrCat(what, " is empty"));
  if (image.type() != CV_8UC3) {
    return absl::InvalidArgumentError(absl::StrCat(what, " must be 8-bit BGR (CV_8UC3), got type ",
                                                   image.type(), " with ", image.channels(),
                                                   " channels"));
  }
  return absl::OkStatus();
}

cv::Mat CropWithBorder(const cv::Mat& image, const cv::Rect& roi) {
  cv::Mat out = cv::Mat::zeros(std::max(roi.height, 1), std::max(roi.width, 1), image.type());
  const cv::Rect inside = roi & cv::Rect(0, 0, image.cols, image.rows);
  if (inside.area() > 0) {
    image(inside).copyTo(
        out(cv::Rect(inside.x - roi.x, inside.y - roi.y, inside.width, inside.height)));
  }
  return out;
}

cv::Rect2f ClipToImage(const cv::Rect2f& rect, cv::Size size) {
  const float x0 = std::clamp(rect.x, 0.0f, static_cast<float>(size.width));
  const float y0 = std::clamp(rect.y, 0.0f, static_cast<float>(size.height));
  const float x1 = std::clamp(rect.x + rect.width, 0.0f, static_cast<float>(size.width));
  const float y1 = std::clamp(rect.y + rect.height, 0.0f, static_cast<float>(size.height));
  return {x0, y0, std::max(0.0f, x1 - x0), std::max(0.0f, y1 - y0)};
}

cv::Mat LetterboxInto(const cv::Mat& image, cv::Size size, bool centre, Letterbox* box) {
  const double scale = std::min(static_cast<double>(size.width) / image.cols,
                                static_cast<double>(size.height) / image.rows);
  const int w = std::clamp(static_cast<int>(std::lround(image.cols * scale)), 1, size.width);
  const int h = std::clamp(static_cast<int>(std::lround(image.rows * scale)), 1, size.height);
  const int x0 = centre ? (size.width - w) / 2 : 0;
  const int y0 = centre ? (size.height - h) / 2 : 0;
  cv::Mat out = cv::Mat::zeros(size, image.type());
  // INTER_AREA for shrinking (no aliasing), linear for enlarging.
  cv::resize(image, out(cv::Rect(x0, y0, w, h)), cv::Size(w, h), 0, 0,
             scale < 1.0 ? cv::INTER_AREA : cv::INTER_LINEAR);
  box->scale = scale;
  box->offset = cv::Point2f(static_cast<float>(x0), static_cast<float>(y0));
  return out;
}

double Sharpness(const cv::Mat& bgr, const cv::Rect2f& box) {
  const cv::Rect roi = cv::Rect(ClipToImage(box, bgr.size()));
  if (roi.width < 2 || roi.height < 2) return 0.0;
  cv::Mat grey, lap;
  cv::cvtColor(bgr(roi), grey, cv::COLOR_BGR2GRAY);
  cv::resize(grey, grey, cv::Size(112, 112), 0, 0, cv::INTER_AREA);
  cv::Laplacian(grey, lap, CV_64F);
  cv::Scalar mean, stddev;
  cv::meanStdDev(lap, mean, stddev);
  return stddev[0] * stddev[0];
}

}  // namespace tether::perception
