// rgm export: turn a training output into a model file to ship: optimizer
// state dropped, evaluation iterations set, optionally half precision.
#include "network/weights.h"
#include "plugin/commands.h"
#include "util/logging.h"
#include "util/options.h"

namespace rgm {

int RunExport(int argc, char** argv) {
  std::string input_path, output_path, eval_iterations;
  bool half = false;
  OptionParser p("rgm export --input_path MODEL --output_path FILE [options]\n\n"
                 "Writes a model file for matching from a training output (model.rgmw or checkpoint.rgmw):\n"
                 "the network and its uncertainty head with the options and training facts they were made with,\n"
                 "without optimizer state. The file is checked by loading it back.");
  p.AddRequired("input_path", &input_path, "weights or checkpoint written by rgm train");
  p.AddRequired("output_path", &output_path, "model file to write");
  p.Add("eval_iterations", &eval_iterations, "refinement iterations at 1/8,1/4,1/2 that matching uses by default");
  p.Add("half", &half, "store floating-point tensors as 16-bit floats (half the size)");
  if (!p.Parse(argc, argv)) return 0;

  WeightsFile file = ReadWeightsFile(input_path);
  // Rebuild the network first: a file that does not load is not exported.
  MatcherNet net = MatcherNetFromFile(file, input_path, "optim.");
  WeightsFile out;
  for (const auto& [k, v] : file.meta) {
    if (k.rfind("optim.", 0) != 0 && k != "train.rng") out.meta[k] = v;
  }
  for (auto& t : file.tensors) {
    if (t.first.rfind("optim.", 0) != 0) out.tensors.push_back(t);
  }
  if (!eval_iterations.empty()) {
    RGMOptions o = net->options();
    o.eval_iters = ParseIterations(eval_iterations, "eval_iterations");
    try {
      o.Check();
    } catch (const UserError& e) {
      RGM_USER_ERROR << "--eval_iterations " << eval_iterations << ": " << e.what();
    }
    WriteOptionsMeta(o, &out.meta);
  }
  if (!out.meta.count("export.source")) out.meta["export.source"] = input_path;  // a re-export keeps the first
  out.meta["export.half"] = half ? "1" : "0";
  WriteWeightsFile(output_path, out, half);
  std::map<std::string, std::string> meta;
  MatcherNet check = LoadMatcherNet(output_path, &meta);
  const auto& it = check->options().eval_iters;
  LOG_INFO << output_path << ": preset " << check->options().preset << ", stage "
           << (meta.count("train.stage") ? meta["train.stage"] : "?") << " step "
           << (meta.count("train.step") ? meta["train.step"] : "?") << ", eval iterations " << it[0] << ","
           << it[1] << "," << it[2] << (half ? ", half precision" : "") << ", " << out.tensors.size() << " tensors";
  return 0;
}

}  // namespace rgm
