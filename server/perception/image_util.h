#pragma once
// Small image helpers shared by the perception stages.

#include "absl/status/status.h"
#include "opencv2/core.hpp"

namespace tether::perception {

// OK for a non-empty CV_8UC3 image; InvalidArgument naming `what` otherwise.
absl::Status CheckBgrImage(const cv::Mat& image, const char* what);

// The part of `image` under `roi`, padded with zeros where `roi` leaves the
// image (so crops near the border keep their size and centre). A copy.
cv::Mat CropWithBorder(const cv::Mat& image, const cv::Rect& roi);

// `rect` intersected with the image area.
cv::Rect2f ClipToImage(const cv::Rect2f& rect, cv::Size size);

// How an image was scaled and padded into a network input: input = image *
// scale + offset.
struct Letterbox {
  double scale = 1.0;
  cv::Point2f offset{0.0f, 0.0f};
  cv::Point2f ToImage(const cv::Point2f& input_px) const {
    return {static_cast<float>((input_px.x - offset.x) / scale),
            static_cast<float>((input_px.y - offset.y) / scale)};
  }
  cv::Rect2f ToImage(const cv::Rect2f& input_rect) const {
    const cv::Point2f tl = ToImage(input_rect.tl());
    return {tl.x, tl.y, static_cast<float>(input_rect.width / scale),
            static_cast<float>(input_rect.height / scale)};
  }
};

// Sharpness of the face (or any region) under `box`: the variance of the
// Laplacian of its grey image resized to 112x112 (the face crop's size, so
// faces of any size compare). A blurred or out-of-focus face scores low.
double Sharpness(const cv::Mat& bgr, const cv::Rect2f& box);

// Resizes `image` to fit inside `size` with its aspect ratio kept and pads the
// rest with zeros: at the top left, or centred when `centre` is true.
cv::Mat LetterboxInto(const cv::Mat& image, cv::Size size, bool centre, Letterbox* box);

}  // namespace tether::perception
