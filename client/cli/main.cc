// rgbd: the command-line client (docs/CONTRACT.md). A thin main: the subcommands live in cmd_*.cc.
#include <cstdio>

#include <CLI/CLI.hpp>

#include "client/cli/commands.h"
#include "client/cli/terminal_text.h"

int main(int argc, char** argv) {
  CLI::App app{"rgbd: RGB-D reconstruction client (upload, status, watch, list, cancel, fetch) and offline "
               "tools (reconstruct, eval, calibrate)"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "rgbd 0.1.0");
  rgbd::cli::RegisterEval(app);
#ifdef RGBD_HAVE_PIPELINE
  rgbd::cli::RegisterReconstruct(app);
#endif
#ifdef RGBD_HAVE_CALIBRATION
  rgbd::cli::RegisterCalibrate(app);
#endif
#ifdef RGBD_HAVE_CLIENT_SDK
  rgbd::cli::RegisterJobs(app);
#endif
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const std::exception& e) {
    // The last guard (the commands report their errors themselves): an exception from a library
    // on a bad file is a one-line failure, never an abort with a core dump.
    std::fprintf(stderr, "rgbd: %s\n", rgbd::cli::OneLine(e.what()).c_str());
    return 1;
  }
  return rgbd::cli::ExitCode();
}

namespace rgbd::cli {
int& ExitCode() {
  static int code = 0;
  return code;
}
}  // namespace rgbd::cli
