// rgm: RGM dense matching for COLMAP.
#include <torch/torch.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <iostream>
#include <string>
#include <vector>

#include <opencv2/core/version.hpp>

#include "git_revision.h"
#include "network/precision.h"
#include "network/weights.h"
#include "plugin/commands.h"
#include "util/allocator.h"
#include "util/logging.h"
#include "util/threads.h"

namespace {

struct Command {
  const char* name;
  int (*run)(int, char**);
  const char* help;
};

const std::vector<Command>& Commands() {
  static const std::vector<Command> commands = {
#ifndef RGM_TRAINING_ONLY
      // The stages (plugin/cmd_pipeline.cc).
      {"database_creator", rgm::RunDatabaseCreator, "create a COLMAP database (and add images)"},
      {"match", rgm::RunMatch, "dense RGM matching into keypoints and matches (or one shard of the pairs)"},
      {"merge_shards", rgm::RunMergeShards, "the shards of rgm match --Shard.* into the database's keypoints and matches"},
      {"verify", rgm::RunVerify, "geometric verification into two_view_geometries"},
      {"map", rgm::RunMap, "colmap mapper + bundle_adjuster, or the global path (--Mapper.type global)"},
      // The whole job and what it shows (cmd_pipeline.cc, cmd_report.cc, cmd_posegraph.cc).
      {"reconstruct", rgm::RunReconstruct, "all of the above, from an image folder"},
      {"report", rgm::RunReportCommand, "WS/report.html: what registered, what did not, and why (any workspace)"},
      {"localize", rgm::RunLocalizeCommand, "pose query photographs against a workspace's model (hloc's poses file)"},
      {"posegraph", rgm::RunPoseGraphCommand, "initial poses from the view graph (rotation + position averaging)"},
      // Pairs, the model and measurements (cmd_pair.cc, cmd_train.cc, cmd_eval.cc, cmd_export.cc).
      {"pair", rgm::RunPair, "match two images: flows, certainties, matches, pictures"},
      {"eval", rgm::RunEval, "evaluate: rgm eval flow | pose | sfm | recall_plot"},
#endif
      // A training-only build (-DRGM_TRAINING_ONLY=ON, for a GPU machine) has these two alone.
      {"train", rgm::RunTrain, "train the network (stage matching, then uncertainty)"},
      {"export", rgm::RunExport, "a training output as a model file to ship (eval iterations, half precision)"},
  };
  return commands;
}

void PrintUsage() {
  std::cout << "RGM for COLMAP: learned dense matching into COLMAP databases (3.8 to 4.2)\n\n"
            << "Usage: rgm COMMAND [options]   (rgm COMMAND --help lists the options)\n\nCommands:\n";
  for (const Command& c : Commands()) std::printf("  %-18s %s\n", c.name, c.help);
}

// The default model: its path, training step and checksum.
std::string ModelLine() {
  try {
    const std::string path = rgm::DefaultWeightsPath();
    const rgm::WeightsFile f = rgm::ReadWeightsFile(path);
    const auto step = f.meta.find("train.step");
    return path + " (preset " + (f.meta.count("option.preset") ? f.meta.at("option.preset") : "?") + ", step " +
           (step == f.meta.end() ? "?" : step->second) + ", checksum " +
           (f.checksum ? rgm::ChecksumHex(f.checksum) : "none") + ")";
  } catch (const std::exception& e) {
    return std::string("not usable: ") + e.what();
  }
}

void PrintVersion() {
  std::cout << "rgm " << RGM_VERSION << " (RGM for COLMAP), built from " << RGM_GIT_REVISION << "\n"
            << "LibTorch " << TORCH_VERSION << (torch::cuda::is_available() ? ", CUDA available" : ", CPU") << "; OpenCV "
            << CV_VERSION << "; bfloat16 on this CPU: " << (rgm::CpuHasNativeBfloat16() ? "native" : "emulated")
            << "; --Matcher.precision auto: "
            << rgm::ChoiceName(rgm::PrecisionChoices(), rgm::ResolvePrecision(rgm::Precision::kAuto, false))
            << "\n"
            << "BLAS (float32 products): " << rgm::BlasLibrary() << "\n"
            << "heap: " << rgm::HeapSetup() << "\n"
            << "model: " << ModelLine() << "\n"
            << "databases: COLMAP 3.8 to 4.2 schemas (a new one: that of the colmap at hand); mapping: the colmap binary on "
               "PATH (or --colmap_path)\n";
}

}  // namespace

int main(int argc, char** argv) {
  rgm::KeepLargeFreedBlocks();
  if (argc >= 2 && (!std::strcmp(argv[1], "--version") || !std::strcmp(argv[1], "version"))) {
    PrintVersion();
    return 0;
  }
  if (argc < 2 || !std::strcmp(argv[1], "-h") || !std::strcmp(argv[1], "--help") || !std::strcmp(argv[1], "help")) {
    PrintUsage();
    return argc < 2 ? 1 : 0;
  }
  for (const Command& c : Commands()) {
    if (std::strcmp(argv[1], c.name) != 0) continue;
    try {
      const int status = c.run(argc, argv);
      // The command's work is done and its files are closed: leave without
      // the static destructors (LibTorch's operator registry, the thread
      // pools), which took 0.05-0.1 s of every run.
      std::cout.flush();
      std::cerr.flush();
      std::fflush(nullptr);
      std::_Exit(status);
    } catch (const rgm::UserError& e) {
      std::cerr << "rgm " << c.name << ": error: " << e.what() << std::endl;
      return 1;
    } catch (const c10::Error& e) {
      std::cerr << "rgm " << c.name << ": internal error: " << e.what_without_backtrace() << std::endl;
      return 2;
    } catch (const std::exception& e) {
      std::cerr << "rgm " << c.name << ": internal error: " << e.what() << std::endl;
      return 2;
    }
  }
  std::cerr << "rgm: unknown command '" << argv[1] << "' (rgm --help lists the commands)" << std::endl;
  return 1;
}
