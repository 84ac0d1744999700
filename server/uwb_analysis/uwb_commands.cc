#include "server/uwb_analysis/uwb_commands.h"

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "server/config/config.h"
#include "server/tools/flags.h"
#include "server/uwb_analysis/calibration_report.h"
#include "server/uwb_analysis/cucudasluv.h"
#include "server/uwb_analysis/obstruction.h"
#include "server/uwb_analysis/obstruction_report.h"

#ifndef TETHER_DEFAULT_ASSETS_DIR
#define TETHER_DEFAULT_ASSETS_DIR "../shared/assets"
#endif

namespace tether::uwb_analysis {
namespace {

bool WriteFile(const std::string& path, const std::string& text) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f << text;
  f.close();
  return static_cast<bool>(f);
}

std::string CommandLine(const std::vector<std::string>& head, absl::Span<const std::string> args) {
  std::vector<std::string> words = head;
  words.insert(words.end(), args.begin(), args.end());
  return absl::StrJoin(words, " ");
}

constexpr char kObstructionUsage[] =
    "Usage: tether evaluate-obstruction [--assets DIR] [--markdown FILE] [--csv FILE]\n"
    "Evaluates the obstruction (NLOS) rule on the Kolakowski DW1000 CIR logs\n"
    "(DIR/uwb/kolakowski_cirs_2018) and cross-checks it on the cucudasluv logs\n"
    "(DIR/uwb/cucudasluv_static, when present); prints the report as Markdown\n"
    "(docs/uwb-obstruction.md).\n\n"
    "  --assets DIR     the shared assets (default: $TETHER_ASSETS_DIR, else the build's\n"
    "                   TETHER_DEFAULT_ASSETS_DIR)\n"
    "  --markdown FILE  also write the report to FILE\n"
    "  --csv FILE       write the per-range features and errors as CSV\n"
    "  --help           this text\n";

constexpr char kCalibrateUsage[] =
    "Usage: tether calibrate uwb [--cucudasluv DIR] [--fit-heights H[,H...]]\n"
    "                            [--recording FILE ...] [--config FILE]\n"
    "                            [--cucudasluv-anchors ID[,ID...]] [--out FILE]\n"
    "                            [--markdown FILE]\n"
    "Fits each anchor's distance-dependent range offset and its sigma on LOS\n"
    "ranges with ground truth, checks the fit on data not used for it, prints the\n"
    "report (Markdown, docs/uwb-calibration.md) and the `uwb:` configuration\n"
    "section (YAML).\n\n"
    "  --cucudasluv DIR          the cucudasluv static logs ({LOS,NLOS}/height_<cm>cm/<d>m.csv)\n"
    "  --fit-heights H[,H...]    cucudasluv LOS anchor heights [cm] to fit on (default 100.0);\n"
    "                            the other heights are the held-out check\n"
    "  --cucudasluv-anchors IDS  anchors the cucudasluv fit applies to (default: all)\n"
    "  --recording FILE ...      tetherd recordings with ground truth (simulator); repeatable,\n"
    "                            or several files after one flag\n"
    "  --config FILE             the configuration whose anchors are calibrated (default: the\n"
    "                            first recording's, else the built-in defaults)\n"
    "  --out FILE                write the YAML there (default: print it after the report)\n"
    "  --markdown FILE           also write the report to FILE\n"
    "  --help                    this text\n";

}  // namespace

std::string DefaultAssetsDir() {
  const char* env = std::getenv("TETHER_ASSETS_DIR");
  return env != nullptr && env[0] != '\0' ? env : TETHER_DEFAULT_ASSETS_DIR;
}

int RunEvaluateObstructionCommand(absl::Span<const std::string> args, std::ostream& out,
                                  std::ostream& err) {
  const absl::StatusOr<tools::Flags> flags =
      tools::SplitFlags(args, {"--assets", "--markdown", "--csv"});
  if (!flags.ok()) {
    err << "tether evaluate-obstruction: " << flags.status().message() << "\n"
        << "Run 'tether evaluate-obstruction --help' for usage.\n";
    return 2;
  }
  if (flags->help) {
    out << kObstructionUsage;
    return 0;
  }
  std::string assets = DefaultAssetsDir(), markdown, csv;
  for (const tools::Flag& f : flags->flags) {
    if (f.value.empty()) {
      err << "tether evaluate-obstruction: " << f.name << ": missing value\n";
      return 2;
    }
    if (f.name == "--assets") assets = f.value;
    if (f.name == "--markdown") markdown = f.value;
    if (f.name == "--csv") csv = f.value;
  }
  const absl::StatusOr<ObstructionDataset> data =
      LoadKolakowskiDataset(assets + "/uwb/kolakowski_cirs_2018");
  if (!data.ok()) {
    err << "tether evaluate-obstruction: " << data.status().message()
        << " (set --assets or TETHER_ASSETS_DIR)\n";
    return 1;
  }
  std::vector<CucudasluvFile> cucudasluv;
  const std::string cu_dir = assets + "/uwb/cucudasluv_static";
  std::error_code ec;
  if (std::filesystem::is_directory(cu_dir, ec)) {
    absl::StatusOr<std::vector<CucudasluvFile>> c = ReadCucudasluvDir(cu_dir);
    if (!c.ok()) {
      err << "tether evaluate-obstruction: " << c.status().message() << "\n";
      return 1;
    }
    cucudasluv = *std::move(c);
  }
  const ObstructionReport report = BuildObstructionReport(*data);
  const std::string md = ObstructionMarkdown(
      *data, report, cucudasluv, CommandLine({"tether", "evaluate-obstruction"}, args));
  out << md;
  if (!markdown.empty() && !WriteFile(markdown, md)) {
    err << "tether evaluate-obstruction: --markdown " << markdown << ": cannot write the file\n";
    return 1;
  }
  if (!csv.empty() && !WriteFile(csv, SamplesCsv(*data))) {
    err << "tether evaluate-obstruction: --csv " << csv << ": cannot write the file\n";
    return 1;
  }
  return 0;
}

int RunCalibrateCommand(absl::Span<const std::string> args, std::ostream& out, std::ostream& err) {
  auto usage_error = [&](const std::string& message) {
    err << "tether calibrate: " << message << "\nRun 'tether calibrate uwb --help' for usage.\n";
    return 2;
  };
  if (args.empty() || args[0] == "--help" || args[0] == "-h") {
    if (args.empty()) return usage_error("expected the sensor to calibrate: uwb");
    out << kCalibrateUsage;
    return 0;
  }
  if (args[0] != "uwb") {
    return usage_error(absl::StrCat("unknown sensor \"", args[0], "\" (known: uwb)"));
  }
  // "--recording A B C": the files after one flag, up to the next flag.
  std::vector<std::string> expanded;
  for (size_t i = 1; i < args.size(); ++i) {
    expanded.push_back(args[i]);
    if (args[i] == "--recording") {
      if (i + 1 < args.size()) expanded.push_back(args[++i]);
      while (i + 1 < args.size() && !absl::StartsWith(args[i + 1], "-")) {
        expanded.push_back("--recording");
        expanded.push_back(args[++i]);
      }
    }
  }
  const absl::StatusOr<tools::Flags> flags =
      tools::SplitFlags(expanded, {"--cucudasluv", "--fit-heights", "--recording", "--config",
                                   "--cucudasluv-anchors", "--out", "--markdown"});
  if (!flags.ok()) return usage_error(std::string(flags.status().message()));
  if (flags->help) {
    out << kCalibrateUsage;
    return 0;
  }
  CalibrationInputs inputs;
  std::string cucudasluv_dir, config_path, out_path, markdown;
  for (const tools::Flag& f : flags->flags) {
    if (f.value.empty()) return usage_error(absl::StrCat(f.name, ": missing value"));
    if (f.name == "--cucudasluv") {
      cucudasluv_dir = f.value;
    } else if (f.name == "--fit-heights") {
      inputs.fit_heights_cm.clear();
      for (absl::string_view h : absl::StrSplit(f.value, ',')) {
        double v = 0.0;
        if (!absl::SimpleAtod(h, &v) || !std::isfinite(v)) {
          return usage_error(absl::StrCat("--fit-heights \"", f.value,
                                          "\": expected heights in cm, e.g. 100.0 or 50.0,137.5"));
        }
        inputs.fit_heights_cm.push_back(v);
      }
    } else if (f.name == "--recording") {
      inputs.recordings.push_back(f.value);
    } else if (f.name == "--config") {
      config_path = f.value;
    } else if (f.name == "--cucudasluv-anchors") {
      inputs.cucudasluv_anchors = absl::StrSplit(f.value, ',', absl::SkipEmpty());
    } else if (f.name == "--out") {
      out_path = f.value;
    } else if (f.name == "--markdown") {
      markdown = f.value;
    }
  }
  if (cucudasluv_dir.empty() && inputs.recordings.empty()) {
    return usage_error("no calibration data: give --cucudasluv DIR and/or --recording FILE");
  }
  if (!config_path.empty()) {
    config::TetherConfig base;
    if (!config::LoadToolConfig("tether calibrate", config_path, err, &base)) return 2;
    inputs.base = base;
  }
  if (!cucudasluv_dir.empty()) {
    absl::StatusOr<std::vector<CucudasluvFile>> c = ReadCucudasluvDir(cucudasluv_dir);
    if (!c.ok()) {
      err << "tether calibrate: --cucudasluv: " << c.status().message() << "\n";
      return 1;
    }
    inputs.cucudasluv = *std::move(c);
  }
  const absl::StatusOr<CalibrationRun> run = RunCalibration(inputs);
  if (!run.ok()) {
    err << "tether calibrate: " << run.status().message() << "\n";
    return absl::IsInvalidArgument(run.status()) ? 2 : 1;
  }
  const std::string md = CalibrationMarkdown(*run, CommandLine({"tether", "calibrate"}, args));
  out << md;
  if (!markdown.empty() && !WriteFile(markdown, md)) {
    err << "tether calibrate: --markdown " << markdown << ": cannot write the file\n";
    return 1;
  }
  if (out_path.empty()) {
    out << "\n" << run->yaml;
  } else if (!WriteFile(out_path, run->yaml)) {
    err << "tether calibrate: --out " << out_path << ": cannot write the file\n";
    return 1;
  } else {
    err << "tether calibrate: wrote " << out_path << "\n";
  }
  return 0;
}

}  // namespace tether::uwb_analysis
