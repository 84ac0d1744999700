#pragma once
// The Markdown report of `tether evaluate-obstruction` (docs/uwb-obstruction.md).

#include <string>
#include <vector>

#include "server/uwb_analysis/cucudasluv.h"
#include "server/uwb_analysis/obstruction.h"

namespace tether::uwb_analysis {

// `cucudasluv` may be empty (the cross-check section then says so).
// `command` is the command line written into the header.
std::string ObstructionMarkdown(const ObstructionDataset& data, const ObstructionReport& report,
                                const std::vector<CucudasluvFile>& cucudasluv,
                                const std::string& command);

}  // namespace tether::uwb_analysis
