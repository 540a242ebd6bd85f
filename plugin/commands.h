// The subcommands of the `rgm` program. Each parses its own options
// (`--help` lists them) and returns the process exit code.
#pragma once

namespace rgm {

// cmd_pipeline.cc: the stages, and reconstruct.
int RunDatabaseCreator(int argc, char** argv);
int RunMatch(int argc, char** argv);
int RunMergeShards(int argc, char** argv);
int RunVerify(int argc, char** argv);
int RunMap(int argc, char** argv);
int RunReconstruct(int argc, char** argv);

// cmd_report.cc, cmd_posegraph.cc
int RunReportCommand(int argc, char** argv);
int RunPoseGraphCommand(int argc, char** argv);

// cmd_localize.cc
int RunLocalizeCommand(int argc, char** argv);

// cmd_pair.cc, cmd_train.cc, cmd_eval.cc, cmd_export.cc
int RunPair(int argc, char** argv);
int RunTrain(int argc, char** argv);
int RunEval(int argc, char** argv);
int RunExport(int argc, char** argv);

}  // namespace rgm
