#include <map>
#include <mutex>
#include <set>
#include <opencv2/core.hpp>
#include <thread>

#include "pipeline/stages.h"
#include "global/view_graph.h"
#include "util/logging.h"
#include "util/options.h"
#include "util/progress.h"

namespace rgm {
namespace {

// The verified pairs whose rotation contradicts most of their triangles
// (FilterByTriangles on the view graph the global path reads), written again
// with no inliers. Returns how many.
int LeaveOutCycleOutliers(Database& db, const VerifyStageOptions& o) {
  ViewGraphOptions options;
  options.max_cycle_error_deg = o.max_cycle_error_deg;
  ViewGraphReport report;
  ViewGraph graph = ReadViewGraph(db, options, &report);
  std::set<std::pair<int64_t, int64_t>> before;
  for (const ViewGraphEdge& e : graph.edges) before.insert({e.image_id1, e.image_id2});
  FilterByTriangles(&graph, o.max_cycle_error_deg);
  for (const ViewGraphEdge& e : graph.edges) before.erase({e.image_id1, e.image_id2});
  if (before.empty()) return 0;
  DatabaseTransaction transaction(&db);
  for (const auto& [a, b] : before) {
    TwoViewGeometry none;
    none.config = kUndefined;
    db.WriteTwoViewGeometry(a, b, none);
  }
  transaction.Commit();
  std::string names;
  for (const auto& [a, b] : before) {
    names += (names.empty() ? "" : ", ") + graph.images.at(a).name + " - " + graph.images.at(b).name;
  }
  LOG_INFO << "cycle check: " << before.size() << " verified pairs contradict their triangles through third images "
           << "and are left out: " << names;
  return static_cast<int>(before.size());
}

}  // namespace

void VerifyStageOptions::Check() const {
  geometry.Check();
  CheckOption(threads >= 0, "threads", threads, "must not be negative (0: all cores)");
  CheckOption(max_cycle_error_deg > 0, "TwoViewGeometry.max_cycle_error", max_cycle_error_deg, "must be positive");
}

VerifyStats RunVerifyStage(Database& db, const VerifyStageOptions& o) {
  o.Check();
  VerifyStats stats;
  const auto pairs = db.ReadMatchedPairs();
  stats.pairs_total = static_cast<int>(pairs.size());
  if (pairs.empty()) {
    if (db.NumKeypointRows() > 0) {
      RGM_USER_ERROR << db.path() << ": matching found no correspondences in any pair of its " << db.NumImages()
                     << " images (do they overlap? the match log says how many each pair kept)";
    }
    RGM_USER_ERROR << db.path() << ": the database holds no keypoints or matches yet (run rgm match first)";
  }
  std::vector<std::pair<int64_t, int64_t>> todo;
  for (const auto& p : pairs) {
    if (!o.overwrite && db.ExistsTwoViewGeometry(p.first, p.second)) {
      ++stats.pairs_skipped;
    } else {
      todo.push_back(p);
    }
  }
  if (stats.pairs_skipped > 0) LOG_INFO << "resuming: " << stats.pairs_skipped << " pairs verified earlier";
  std::map<int64_t, Camera> cameras;
  for (const Camera& c : db.ReadAllCameras()) cameras[c.camera_id] = c;
  std::map<int64_t, int64_t> camera_of;
  for (const Image& im : db.ReadAllImages()) camera_of[im.image_id] = im.camera_id;
  std::map<int64_t, Keypoints> keypoints;
  auto keypoints_of = [&](int64_t id) -> const Keypoints& {
    auto it = keypoints.find(id);
    if (it == keypoints.end()) it = keypoints.emplace(id, db.ReadKeypoints(id)).first;
    return it->second;
  };

  ProgressBar bar("verifying", static_cast<int64_t>(todo.size()), "pairs");
  const size_t batch = 64;
  const int threads = o.threads > 0 ? o.threads : std::max(1u, std::thread::hardware_concurrency());
  // --threads is the size of OpenCV's pool for this stage (restored after);
  // every pair is its own stripe, so uneven pairs balance.
  struct PoolSize {
    int previous = cv::getNumThreads();
    explicit PoolSize(int n) { cv::setNumThreads(n); }
    ~PoolSize() { cv::setNumThreads(previous); }
  } pool(threads);
  for (size_t start = 0; start < todo.size(); start += batch) {
    const size_t end = std::min(todo.size(), start + batch);
    struct Job {
      const Camera* c1;
      const Camera* c2;
      const Keypoints* k1;
      const Keypoints* k2;
      FeatureMatches matches;
      TwoViewGeometry result;
    };
    std::vector<Job> jobs;
    for (size_t k = start; k < end; ++k) {
      const auto [a, b] = todo[k];
      Job j{&cameras.at(camera_of.at(a)), &cameras.at(camera_of.at(b)), &keypoints_of(a), &keypoints_of(b),
            db.ReadMatches(a, b), {}};
      for (const auto& m : j.matches) {
        if (m[0] >= j.k1->size() || m[1] >= j.k2->size()) {
          RGM_USER_ERROR << db.path() << ": matches of images " << a << " and " << b << " index missing keypoints";
        }
      }
      jobs.push_back(std::move(j));
    }
    cv::parallel_for_(cv::Range(0, static_cast<int>(jobs.size())), [&](const cv::Range& r) {
      for (int i = r.start; i < r.end; ++i) {
        Job& j = jobs[i];
        j.result = EstimateTwoViewGeometry(*j.c1, *j.k1, *j.c2, *j.k2, j.matches, o.geometry);
      }
    }, static_cast<double>(jobs.size()));
    DatabaseTransaction transaction(&db);
    for (size_t k = start; k < end; ++k) {
      const Job& j = jobs[k - start];
      db.WriteTwoViewGeometry(todo[k].first, todo[k].second, j.result);
      ++stats.configs[j.result.config];
      stats.inlier_matches += static_cast<int64_t>(j.result.inlier_matches.size());
      ++stats.pairs_verified;
    }
    transaction.Commit();
    bar.Advance(static_cast<int64_t>(end - start));
  }
  bar.Finish();
  std::string summary;
  for (const auto& [config, count] : stats.configs) {
    summary += std::string(summary.empty() ? "" : ", ") + TwoViewConfigName(config) + " " + std::to_string(count);
  }
  LOG_INFO << "verified " << stats.pairs_verified << " pairs: " << (summary.empty() ? "none" : summary) << "; "
           << stats.inlier_matches << " inlier matches";
  if (o.cycle_check && stats.pairs_verified > 0) stats.pairs_cycle_dropped = LeaveOutCycleOutliers(db, o);
  return stats;
}

}  // namespace rgm
