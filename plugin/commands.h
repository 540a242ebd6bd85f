// The subcommands of the `rgm` program. Each parses its own options
// (`--help` lists them) and returns the process exit code.
#pragma once

namespace rgm {

int RunDatabaseCreator(int argc, char** argv);
int RunMatch(int argc, char** argv);
int RunMergeShards(int argc, char** argv);
int RunVerify(int argc, char** argv);
int RunMap(int argc, char** argv);
int RunReconstruct(int argc, char** argv);
int RunPair(int argc, char** argv);
int RunTrain(int argc, char** argv);
int RunEval(int argc, char** argv);
int RunExport(int argc, char** argv);
int RunPoseGraphCommand(int argc, char** argv);
int RunReportCommand(int argc, char** argv);

}  // namespace rgm
