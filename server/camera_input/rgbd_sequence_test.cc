// The sequence readers on small synthetic sequences: both layouts, the
// timestamps, the depth conversion, TUM's association, and every error a
// broken sequence can give (naming the file and line).

#include "server/camera_input/rgbd_sequence.h"

#include <filesystem>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/imgcodecs.hpp"
#include "server/camera_input/sequence_test_util.h"

namespace tether::camera_input {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;
using ::testing::Pair;
using testing::ScopedTempDir;
using testing::TestFrame;
using testing::WriteText;

// 1305031102.175304 s: the first frame of TUM's fr1/xyz.
const absl::Time kT0 = absl::FromUnixMicros(1305031102175304);

SequenceIntrinsics SmallIntrinsics(double depth_scale) {
  SequenceIntrinsics k;
  k.intrinsics.width = 32;
  k.intrinsics.height = 24;
  k.intrinsics.fx = 30.0;
  k.intrinsics.fy = 31.0;
  k.intrinsics.cx = 15.5;
  k.intrinsics.cy = 11.5;
  k.depth_scale = depth_scale;
  return k;
}

// Frame i: colour grey level 10 i, depth (1 + i / 4) m with a hole at (0, 0).
std::vector<TestFrame> SmallFrames(int n, absl::Duration period = absl::Milliseconds(33)) {
  std::vector<TestFrame> frames;
  for (int i = 0; i < n; ++i) {
    TestFrame f;
    f.colour = cv::Mat(24, 32, CV_8UC3, cv::Scalar(10 * i, 10 * i, 10 * i));
    f.depth_m = cv::Mat(24, 32, CV_32F, cv::Scalar(1.0 + 0.25 * i));
    f.depth_m.at<float>(0, 0) = 0.0f;
    f.time = kT0 + period * i;
    frames.push_back(f);
  }
  return frames;
}

std::string Message(const absl::Status& s) { return std::string(s.message()); }

// ---------------------------------------------------------------------------
// Pieces.

TEST(ParseTimestampTest, ExactToTheNanosecond) {
  EXPECT_EQ(ParseTimestamp("1305031102.175304"), kT0);
  EXPECT_EQ(ParseTimestamp("1305031102.175304123"),
            absl::UnixEpoch() + absl::Seconds(1305031102) + absl::Nanoseconds(175304123));
  EXPECT_EQ(ParseTimestamp("1305031102.1753041239"),  // the tenth digit truncated
            absl::UnixEpoch() + absl::Seconds(1305031102) + absl::Nanoseconds(175304123));
  EXPECT_EQ(ParseTimestamp("12"), absl::UnixEpoch() + absl::Seconds(12));
  EXPECT_EQ(ParseTimestamp("0.5"), absl::UnixEpoch() + absl::Milliseconds(500));
  EXPECT_EQ(ParseTimestamp("1e3"), absl::UnixEpoch() + absl::Seconds(1000));
  for (const char* bad : {"", "abc", "-1", "1.2.3", "1,5", "nan", "inf", "0x10"}) {
    EXPECT_EQ(ParseTimestamp(bad), std::nullopt) << bad;
  }
}

TEST(DepthToMillimetresTest, ConvertsUnitsAndKeepsHoles) {
  cv::Mat tum = (cv::Mat_<uint16_t>(1, 5) << 0, 10000, 12500, 1, 65535);
  absl::StatusOr<cv::Mat> mm = DepthToMillimetres(tum, 5000);
  ASSERT_TRUE(mm.ok()) << mm.status();
  EXPECT_EQ(mm->type(), CV_16UC1);
  EXPECT_EQ(mm->at<uint16_t>(0), 0);
  EXPECT_EQ(mm->at<uint16_t>(1), 2000);
  EXPECT_EQ(mm->at<uint16_t>(2), 2500);
  EXPECT_EQ(mm->at<uint16_t>(3), 0);  // 0.2 mm rounds to nothing
  EXPECT_EQ(mm->at<uint16_t>(4), 13107);
  // Millimetres pass through.
  absl::StatusOr<cv::Mat> same = DepthToMillimetres(tum, 1000);
  ASSERT_TRUE(same.ok());
  EXPECT_EQ(cv::countNonZero(*same != tum), 0);
  // Centimetres: 700 cm = 7 m; 65535 cm does not fit millimetres: no depth.
  cv::Mat cm = (cv::Mat_<uint16_t>(1, 2) << 700, 65535);
  absl::StatusOr<cv::Mat> from_cm = DepthToMillimetres(cm, 100);
  ASSERT_TRUE(from_cm.ok());
  EXPECT_EQ(from_cm->at<uint16_t>(0), 7000);
  EXPECT_EQ(from_cm->at<uint16_t>(1), 0);
}

TEST(DepthToMillimetresTest, RefusesOtherTypesAndScales) {
  EXPECT_THAT(Message(DepthToMillimetres(cv::Mat(2, 2, CV_8UC3), 1000).status()),
              HasSubstr("must be 16-bit single-channel, got 8-bit 3-channel"));
  EXPECT_THAT(Message(DepthToMillimetres(cv::Mat(2, 2, CV_32FC1), 1000).status()),
              HasSubstr("got 32-bit float 1-channel"));
  EXPECT_THAT(Message(DepthToMillimetres(cv::Mat(2, 2, CV_16UC1), 0).status()),
              HasSubstr("depth_scale must be > 0"));
}

TEST(ReadTumIndexTest, SkipsCommentsAndBlankLines) {
  ScopedTempDir dir("index");
  WriteText(dir / "rgb.txt",
            "# color images\n# timestamp filename\n\n1305031102.175304 rgb/1305031102.175304.png\n"
            "  1305031102.211214\trgb/1305031102.211214.png   # trailing comment\n");
  absl::StatusOr<std::vector<IndexLine>> lines = ReadTumIndex(dir / "rgb.txt");
  ASSERT_TRUE(lines.ok()) << lines.status();
  ASSERT_EQ(lines->size(), 2u);
  EXPECT_EQ((*lines)[0].time, kT0);
  EXPECT_EQ((*lines)[0].file, "rgb/1305031102.175304.png");
  EXPECT_EQ((*lines)[0].line, 4);
  EXPECT_EQ((*lines)[1].file, "rgb/1305031102.211214.png");
  EXPECT_EQ((*lines)[1].line, 5);
}

TEST(ReadTumIndexTest, MalformedLinesNameFileAndLine) {
  ScopedTempDir dir("bad_index");
  WriteText(dir / "one_field.txt", "# x\n1305031102.175304 rgb/a.png\n1305031102.211214\n");
  EXPECT_EQ(Message(ReadTumIndex(dir / "one_field.txt").status()),
            dir / "one_field.txt" + ":3: expected \"timestamp filename\", got \"1305031102.211214\"");
  WriteText(dir / "three_fields.txt", "1 a.png b.png\n");
  EXPECT_THAT(Message(ReadTumIndex(dir / "three_fields.txt").status()),
              HasSubstr("three_fields.txt:1: expected \"timestamp filename\", got \"1 a.png b.png\""));
  WriteText(dir / "bad_time.txt", "\n\nrgb/a.png 1305031102.175304\n");
  absl::Status s = ReadTumIndex(dir / "bad_time.txt").status();
  EXPECT_TRUE(absl::IsInvalidArgument(s));
  EXPECT_THAT(Message(s), HasSubstr("bad_time.txt:3: expected a timestamp in seconds "
                                    "(e.g. 1305031102.175304), got \"rgb/a.png\""));
  absl::Status missing = ReadTumIndex(dir / "nope.txt").status();
  EXPECT_TRUE(absl::IsNotFound(missing));
  EXPECT_THAT(Message(missing), HasSubstr("nope.txt: cannot open the index file"));
}

std::vector<absl::Time> Ms(const std::vector<double>& ms) {
  std::vector<absl::Time> t;
  for (double m : ms) t.push_back(kT0 + absl::Microseconds(m * 1000.0));
  return t;
}

TEST(AssociateByTimeTest, NearestWithinTheMaximumEachUsedOnce) {
  // 30 Hz colour, depth 7 ms later, one depth frame missing, one extra.
  const auto matches = AssociateByTime(Ms({0, 33, 66, 100}), Ms({7, 40, 107, 120}),
                                       absl::Milliseconds(20));
  EXPECT_THAT(matches, ElementsAre(Pair(0, 0), Pair(1, 1), Pair(3, 2)));
}

TEST(AssociateByTimeTest, GreedyBySmallestDifferenceAsAssociatePy) {
  // Depth 8 is 8 ms from colour 0 and 2 ms from colour 10: colour 10 wins it,
  // colour 0 is left without (associate.py does the same).
  EXPECT_THAT(AssociateByTime(Ms({0, 10}), Ms({8}), absl::Milliseconds(20)),
              ElementsAre(Pair(1, 0)));
  // Then colour 0 takes the next nearest free one.
  EXPECT_THAT(AssociateByTime(Ms({0, 10}), Ms({8, -9}), absl::Milliseconds(20)),
              ElementsAre(Pair(0, 1), Pair(1, 0)));
}

TEST(AssociateByTimeTest, TheMaximumIsExclusiveAndInputsMayBeUnsorted) {
  EXPECT_TRUE(AssociateByTime(Ms({0}), Ms({20}), absl::Milliseconds(20)).empty());
  EXPECT_THAT(AssociateByTime(Ms({0}), Ms({19.999}), absl::Milliseconds(20)),
              ElementsAre(Pair(0, 0)));
  // Sorted by colour time on output.
  EXPECT_THAT(AssociateByTime(Ms({66, 0, 33}), Ms({34, 65, 1}), absl::Milliseconds(20)),
              ElementsAre(Pair(1, 2), Pair(2, 0), Pair(0, 1)));
  EXPECT_TRUE(AssociateByTime({}, Ms({1}), absl::Milliseconds(20)).empty());
}

// ---------------------------------------------------------------------------
// The folder layout.

void ExpectSmallFrame(const perception::Frame& f, int i) {
  EXPECT_EQ(f.colour.type(), CV_8UC3);
  EXPECT_EQ(f.colour.at<cv::Vec3b>(5, 5)[0], 10 * i);
  ASSERT_EQ(f.depth.type(), CV_16UC1);
  EXPECT_EQ(f.depth.size(), f.colour.size());
  EXPECT_EQ(f.depth.at<uint16_t>(5, 5), 1000 + 250 * i);
  EXPECT_EQ(f.depth.at<uint16_t>(0, 0), 0);
}

TEST(FolderSequenceTest, FramesWithTimesFromTimesTxt) {
  ScopedTempDir dir("folder");
  const std::vector<TestFrame> frames = SmallFrames(3);
  testing::WriteFolderSequence(dir.path(), frames, SmallIntrinsics(1000), /*times=*/true);
  absl::StatusOr<std::unique_ptr<RgbdSequenceReader>> r = RgbdSequenceReader::Open(dir.path());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ((*r)->layout(), SequenceLayout::kFolder);
  EXPECT_EQ((*r)->size(), 3u);
  EXPECT_EQ((*r)->info().intrinsics.fx, 30.0);
  EXPECT_FALSE((*r)->info().live);
  EXPECT_THAT((*r)->info().name, HasSubstr("(folder)"));
  for (int i = 0; i < 3; ++i) {
    absl::StatusOr<std::optional<perception::Frame>> f = (*r)->Next();
    ASSERT_TRUE(f.ok()) << f.status();
    ASSERT_TRUE(f->has_value());
    EXPECT_EQ((*f)->frame, static_cast<uint64_t>(i));
    EXPECT_EQ((*f)->capture_time, frames[i].time);
    ExpectSmallFrame(**f, i);
  }
  absl::StatusOr<std::optional<perception::Frame>> end = (*r)->Next();
  ASSERT_TRUE(end.ok());
  EXPECT_FALSE(end->has_value());
  (*r)->Rewind();
  EXPECT_TRUE((*r)->Next()->has_value());
}

TEST(FolderSequenceTest, FixedRateJpegColourOtherScaleAndColorSpelling) {
  ScopedTempDir dir("rate");
  testing::WriteFolderSequence(dir.path(), SmallFrames(2), SmallIntrinsics(5000), /*times=*/false,
                               /*first_number=*/7, ".jpg");
  std::filesystem::rename(dir / "colour", dir / "color");
  RgbdSequenceOptions o;
  o.frame_rate_hz = 30.0;
  absl::StatusOr<std::unique_ptr<RgbdSequenceReader>> r = RgbdSequenceReader::Open(dir.path(), o);
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_EQ((*r)->size(), 2u);
  // Frame N at N / rate.
  EXPECT_EQ((*r)->entries()[0].capture_time, absl::UnixEpoch() + absl::Nanoseconds(233333333));
  EXPECT_EQ((*r)->entries()[1].capture_time, absl::UnixEpoch() + absl::Nanoseconds(266666667));
  absl::StatusOr<perception::Frame> f = (*r)->ReadFrame(1);
  ASSERT_TRUE(f.ok()) << f.status();
  EXPECT_EQ(f->depth.at<uint16_t>(5, 5), 1250);  // 6250 units of 1/5000 m
  EXPECT_NEAR(f->colour.at<cv::Vec3b>(5, 5)[0], 10, 2);  // JPEG
}

TEST(FolderSequenceTest, StartTimeShiftsAndLoopContinues) {
  ScopedTempDir dir("shift");
  const std::vector<TestFrame> frames = SmallFrames(2, absl::Milliseconds(100));
  testing::WriteFolderSequence(dir.path(), frames, SmallIntrinsics(1000), true);
  RgbdSequenceOptions o;
  const absl::Time start = absl::FromUnixSeconds(2000000000);
  o.start_time = start;
  o.loop = true;
  absl::StatusOr<std::unique_ptr<RgbdSequenceReader>> r = RgbdSequenceReader::Open(dir.path(), o);
  ASSERT_TRUE(r.ok()) << r.status();
  std::vector<absl::Time> times;
  std::vector<uint64_t> numbers;
  for (int i = 0; i < 5; ++i) {
    absl::StatusOr<std::optional<perception::Frame>> f = (*r)->Next();
    ASSERT_TRUE(f.ok() && f->has_value());
    times.push_back((*f)->capture_time);
    numbers.push_back((*f)->frame);
  }
  const absl::Duration ms = absl::Milliseconds(1);
  EXPECT_THAT(times, ElementsAre(start, start + 100 * ms, start + 200 * ms, start + 300 * ms,
                                 start + 400 * ms));
  EXPECT_THAT(numbers, ElementsAre(0, 1, 2, 3, 4));
}

TEST(FolderSequenceTest, ErrorsNameTheFile) {
  const SequenceIntrinsics k = SmallIntrinsics(1000);
  {
    ScopedTempDir dir("missing_depth");
    testing::WriteFolderSequence(dir.path(), SmallFrames(3), k, true);
    std::filesystem::remove(dir / "depth/000001.png");
    absl::Status s = RgbdSequenceReader::Open(dir.path()).status();
    EXPECT_TRUE(absl::IsNotFound(s));
    EXPECT_THAT(Message(s), HasSubstr(dir / "depth/000001.png" + ": missing: no depth image for frame 1"));
  }
  {
    ScopedTempDir dir("bad_times");
    testing::WriteFolderSequence(dir.path(), SmallFrames(3), k, false);
    WriteText(dir / "times.txt", "# t\n0.0\n0.033 0.066\n0.1\n");
    EXPECT_EQ(Message(RgbdSequenceReader::Open(dir.path()).status()),
              dir / "times.txt" + ":3: expected one timestamp in seconds per line, got \"0.033 0.066\"");
    WriteText(dir / "times.txt", "0.0\n0.033\n");
    EXPECT_THAT(Message(RgbdSequenceReader::Open(dir.path()).status()),
                HasSubstr("times.txt: 2 timestamps for 3 colour images"));
    WriteText(dir / "times.txt", "0.0\n0.066\n0.033\n");
    EXPECT_THAT(Message(RgbdSequenceReader::Open(dir.path()).status()),
                HasSubstr("times.txt:3: timestamp 0.033 is before the one on line 2"));
    std::filesystem::remove(dir / "times.txt");
    EXPECT_THAT(Message(RgbdSequenceReader::Open(dir.path()).status()),
                HasSubstr("no times.txt and no frame rate"));
  }
  {
    ScopedTempDir dir("bad_name");
    testing::WriteFolderSequence(dir.path(), SmallFrames(1), k, true);
    testing::WriteImage(dir / "colour/frame_1.png", SmallFrames(1)[0].colour);
    EXPECT_THAT(Message(RgbdSequenceReader::Open(dir.path()).status()),
                HasSubstr(dir / "colour/frame_1.png" + ": a colour image must be named by its frame number"));
  }
  {
    ScopedTempDir dir("nothing");
    absl::Status s = RgbdSequenceReader::Open(dir.path()).status();
    EXPECT_TRUE(absl::IsNotFound(s));
    EXPECT_THAT(Message(s), HasSubstr("intrinsics.yaml: no intrinsics file"));
    WriteText(dir / "intrinsics.yaml", FormatIntrinsics(k));
    EXPECT_THAT(Message(RgbdSequenceReader::Open(dir.path()).status()),
                HasSubstr("no colour/ (or color/) folder and no rgb.txt"));
    EXPECT_THAT(Message(RgbdSequenceReader::Open(dir / "absent").status()),
                HasSubstr("absent: no such sequence directory"));
  }
}

TEST(FolderSequenceTest, BadIntrinsicsFileStopsTheOpen) {
  ScopedTempDir dir("bad_k");
  testing::WriteFolderSequence(dir.path(), SmallFrames(1), SmallIntrinsics(1000), true);
  WriteText(dir / "intrinsics.yaml", "width: 32\nheight: 24\nfx: 30\nfy: 30\ncx: 16\ncy: 12\n");
  EXPECT_EQ(Message(RgbdSequenceReader::Open(dir.path()).status()),
            dir / "intrinsics.yaml" +
                ": depth_scale: missing (required: width, height, fx, fy, cx, cy, depth_scale)");
  // The options can give the scale instead, and name another file.
  RgbdSequenceOptions o;
  o.depth_scale = 1000;
  EXPECT_TRUE(RgbdSequenceReader::Open(dir.path(), o).ok());
  WriteText(dir / "cam.json",
            R"({"width": 32, "height": 24, "fx": 30, "fy": 30, "cx": 16, "cy": 12, "depth_scale": 1000})");
  o = {};
  o.intrinsics_path = "cam.json";
  absl::StatusOr<std::unique_ptr<RgbdSequenceReader>> r = RgbdSequenceReader::Open(dir.path(), o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ((*r)->intrinsics().file, dir / "cam.json");
}

TEST(FolderSequenceTest, FrameErrorsNameTheFileAndTheReaderGoesOn) {
  ScopedTempDir dir("frame_errors");
  const SequenceIntrinsics k = SmallIntrinsics(1000);
  testing::WriteFolderSequence(dir.path(), SmallFrames(5), k, true);
  // 1: an 8-bit depth image; 2: depth of another size; 3: not an image.
  testing::WriteImage(dir / "depth/000001.png", cv::Mat(24, 32, CV_8UC3, cv::Scalar(1, 2, 3)));
  testing::WriteImage(dir / "depth/000002.png", cv::Mat(12, 16, CV_16UC1, cv::Scalar(1000)));
  WriteText(dir / "colour/000003.png", "not a png");
  // 4: colour of another size than the intrinsics (and its depth to match).
  testing::WriteImage(dir / "colour/000004.png", cv::Mat(12, 16, CV_8UC3));
  testing::WriteImage(dir / "depth/000004.png", cv::Mat(12, 16, CV_16UC1));
  absl::StatusOr<std::unique_ptr<RgbdSequenceReader>> r = RgbdSequenceReader::Open(dir.path());
  ASSERT_TRUE(r.ok()) << r.status();
  std::vector<std::string> errors;
  int good = 0;
  while (true) {
    absl::StatusOr<std::optional<perception::Frame>> f = (*r)->Next();
    if (!f.ok()) {
      EXPECT_TRUE(absl::IsInvalidArgument(f.status())) << f.status();
      errors.push_back(Message(f.status()));
      continue;
    }
    if (!f->has_value()) break;
    ++good;
  }
  EXPECT_EQ(good, 1);
  ASSERT_EQ(errors.size(), 4u);
  EXPECT_EQ(errors[0], dir / "depth/000001.png" +
                           ": depth must be a 16-bit single-channel image (PNG), got 8-bit 3-channel");
  EXPECT_EQ(errors[1], dir / "depth/000002.png" + ": the depth image is 16x12 but its colour image " +
                           (dir / "colour/000002.png") +
                           " is 32x24: depth must be aligned to colour, pixel for pixel");
  EXPECT_EQ(errors[2], dir / "colour/000003.png" +
                           ": cannot decode the colour image (not an image OpenCV reads)");
  EXPECT_EQ(errors[3], dir / "colour/000004.png" + ": the colour image is 16x12 but the intrinsics (" +
                           (dir / "intrinsics.yaml") + ") are for 32x24");
}

// ---------------------------------------------------------------------------
// The TUM layout.

TEST(TumSequenceTest, AssociatesColourWithTheNearestDepth) {
  ScopedTempDir dir("tum");
  const std::vector<TestFrame> frames = SmallFrames(4);
  // Depth 7 ms after colour; a decoy 25 ms after each colour frame holds 3x the depth.
  testing::WriteTumSequence(dir.path(), frames, SmallIntrinsics(5000), absl::Milliseconds(7),
                            absl::Milliseconds(25));
  absl::StatusOr<std::unique_ptr<RgbdSequenceReader>> r = RgbdSequenceReader::Open(dir.path());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ((*r)->layout(), SequenceLayout::kTum);
  EXPECT_EQ((*r)->unmatched_colour_frames(), 0);
  ASSERT_EQ((*r)->size(), 4u);
  EXPECT_EQ((*r)->info().depth_scale, 5000.0);
  for (int i = 0; i < 4; ++i) {
    absl::StatusOr<std::optional<perception::Frame>> f = (*r)->Next();
    ASSERT_TRUE(f.ok() && f->has_value()) << f.status();
    EXPECT_EQ((*f)->capture_time, frames[i].time);  // the colour frame's timestamp
    EXPECT_EQ((*r)->entries()[i].where, absl::StrCat(dir / "rgb.txt", ":", 4 + i));
    ExpectSmallFrame(**f, i);
  }
}

TEST(TumSequenceTest, ColourWithoutDepthCloseEnoughIsSkipped) {
  ScopedTempDir dir("tum_gap");
  std::vector<TestFrame> frames = SmallFrames(3);
  frames[1].depth_m = cv::Mat();  // no depth frame near colour 1
  testing::WriteTumSequence(dir.path(), frames, SmallIntrinsics(5000), absl::Milliseconds(7));
  absl::StatusOr<std::unique_ptr<RgbdSequenceReader>> r = RgbdSequenceReader::Open(dir.path());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ((*r)->unmatched_colour_frames(), 1);
  ASSERT_EQ((*r)->size(), 2u);
  EXPECT_EQ((*r)->entries()[1].capture_time, frames[2].time);
  // A tighter maximum than the 7 ms offset pairs nothing.
  RgbdSequenceOptions o;
  o.max_time_difference = absl::Milliseconds(5);
  EXPECT_THAT(Message(RgbdSequenceReader::Open(dir.path(), o).status()),
              HasSubstr("the sequence has no frames"));
}

TEST(TumSequenceTest, ErrorsNameTheFileAndLine) {
  const SequenceIntrinsics k = SmallIntrinsics(5000);
  ScopedTempDir dir("tum_errors");
  testing::WriteTumSequence(dir.path(), SmallFrames(3), k, absl::Milliseconds(7));
  const std::string rgb_txt = dir / "rgb.txt";
  std::string good_rgb;
  {
    std::ifstream in(rgb_txt);
    good_rgb.assign(std::istreambuf_iterator<char>(in), {});
  }
  // A malformed line.
  WriteText(rgb_txt, good_rgb + "1305031102.300000rgb/x.png\n");
  EXPECT_EQ(Message(RgbdSequenceReader::Open(dir.path()).status()),
            rgb_txt + ":7: expected \"timestamp filename\", got \"1305031102.300000rgb/x.png\"");
  // A listed colour image that is not there (frame 1's line, 5, names another file).
  const std::string t1 = testing::TumTimestamp(kT0 + absl::Milliseconds(33));
  std::string renamed = good_rgb;
  const size_t at = renamed.find("rgb/" + t1 + ".png");
  ASSERT_NE(at, std::string::npos);
  renamed.replace(at, t1.size() + 8, "rgb/gone.png");
  WriteText(rgb_txt, renamed);
  absl::Status s = RgbdSequenceReader::Open(dir.path()).status();
  EXPECT_TRUE(absl::IsNotFound(s));
  EXPECT_EQ(Message(s), dir / "rgb/gone.png" + " (" + rgb_txt + ":5): no such colour image");
  // A listed depth image that is not there.
  WriteText(rgb_txt, good_rgb);
  const std::string depth_file = testing::TumTimestamp(kT0 + absl::Milliseconds(7)) + ".png";
  std::filesystem::remove(dir / ("depth/" + depth_file));
  EXPECT_EQ(Message(RgbdSequenceReader::Open(dir.path()).status()),
            dir / ("depth/" + depth_file) + " (" + (dir / "depth.txt") + ":4): no such depth image");
  // No depth.txt.
  std::filesystem::remove(dir / "depth.txt");
  s = RgbdSequenceReader::Open(dir.path()).status();
  EXPECT_TRUE(absl::IsNotFound(s));
  EXPECT_THAT(Message(s), HasSubstr(dir / "depth.txt" + ": cannot open the index file"));
}

TEST(TumSequenceTest, WrongDepthTypeNamesTheFileAndTheIndexLine) {
  ScopedTempDir dir("tum_type");
  testing::WriteTumSequence(dir.path(), SmallFrames(1), SmallIntrinsics(5000), absl::Milliseconds(7));
  const std::string depth_file =
      dir / ("depth/" + testing::TumTimestamp(kT0 + absl::Milliseconds(7)) + ".png");
  cv::Mat grey(24, 32, CV_8UC1, cv::Scalar(9));
  testing::WriteImage(depth_file, grey);
  absl::StatusOr<std::unique_ptr<RgbdSequenceReader>> r = RgbdSequenceReader::Open(dir.path());
  ASSERT_TRUE(r.ok()) << r.status();
  absl::StatusOr<std::optional<perception::Frame>> f = (*r)->Next();
  EXPECT_EQ(Message(f.status()),
            depth_file + ": depth must be a 16-bit single-channel image (PNG), got 8-bit 1-channel");
}

TEST(SequenceLayoutTest, ForcedLayoutsLookForTheirFiles) {
  ScopedTempDir dir("forced");
  testing::WriteFolderSequence(dir.path(), SmallFrames(1), SmallIntrinsics(1000), true);
  RgbdSequenceOptions o;
  o.layout = SequenceLayout::kTum;
  EXPECT_THAT(Message(RgbdSequenceReader::Open(dir.path(), o).status()),
              HasSubstr("rgb.txt: cannot open the index file"));
  o.layout = SequenceLayout::kFolder;
  EXPECT_TRUE(RgbdSequenceReader::Open(dir.path(), o).ok());
}

}  // namespace
}  // namespace tether::camera_input
