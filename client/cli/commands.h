// The subcommand groups of `rgbd`. Each group lives in its own cmd_<group>.cc and adds its
// subcommands to the app; main.cc only calls these and runs the parser.
//
// Conventions for every subcommand (docs/CONTRACT.md): `--json` prints one JSON object on stdout;
// on failure the command prints one line `rgbd <cmd>: <reason>` on stderr and exits non-zero
// (1 = the operation failed, 2 = bad usage).
#pragma once

#include <CLI/CLI.hpp>

namespace rgbd::cli {

// Each Register* adds its subcommands; the callback of a subcommand stores its exit code here.
int& ExitCode();

void RegisterEval(CLI::App& app);         // eval
void RegisterReconstruct(CLI::App& app);  // reconstruct
void RegisterCalibrate(CLI::App& app);    // calibrate
void RegisterJobs(CLI::App& app);         // upload, status, watch, list, cancel, delete, fetch

}  // namespace rgbd::cli
