#include <filesystem>
#include <map>

#include "db/exif.h"
#include "pipeline/stages.h"
#include "util/image_io.h"
#include "util/logging.h"
#include "util/options.h"
#include "util/progress.h"

namespace fs = std::filesystem;

namespace rgm {

void RequireMatchableSize(const std::string& path, const cv::Size& size) {
  if (size.width < kMinImageSide || size.height < kMinImageSide) {
    RGM_USER_ERROR << path << ": is " << size.width << "x" << size.height << " pixels, too small to match (at least "
                   << kMinImageSide << " pixels a side)";
  }
}

void ImageReaderOptions::Check() const {
  std::string names;
  bool known = false;
  for (const CameraModelInfo& m : CameraModels()) {
    names += std::string(" ") + m.name;
    known = known || camera_model == m.name;
  }
  CheckOption(known, "ImageReader.camera_model", camera_model, ("unknown camera model (one of:" + names + ")").c_str());
  CheckOption(single_camera + single_camera_per_folder + single_camera_per_image <= 1, "ImageReader.single_camera",
              single_camera,
              "--ImageReader.single_camera, --ImageReader.single_camera_per_folder and "
              "--ImageReader.single_camera_per_image exclude each other");
  if (!camera_params.empty()) {
    try {
      ParseCameraParams(camera_params, static_cast<int>(CameraModelByName(camera_model).id));
    } catch (const UserError& e) {
      ThrowBadOption("ImageReader.camera_params", camera_params, e.what());
    }
  }
  CheckOption(default_focal_length_factor > 0, "ImageReader.default_focal_length_factor", default_focal_length_factor,
              "must be positive");
}

ImportStats ImportImages(Database& db, const std::string& image_path, const ImageReaderOptions& o) {
  o.Check();
  const int model_id = static_cast<int>(CameraModelByName(o.camera_model).id);
  std::vector<double> fixed_params;
  if (!o.camera_params.empty()) fixed_params = ParseCameraParams(o.camera_params, model_id);
  if (o.default_focal_length_factor <= 0) RGM_USER_ERROR << "--ImageReader.default_focal_length_factor must be positive";

  const std::vector<std::string> names = ListImages(image_path);
  ImportStats stats;
  stats.images_total = static_cast<int>(names.size());
  // Cameras shared by key: "" for single_camera, the folder per folder.
  std::map<std::string, int64_t> shared;
  std::map<int64_t, Camera> shared_cameras;
  DatabaseTransaction transaction(&db);
  ProgressBar bar("reading images", static_cast<int64_t>(names.size()), "images");
  for (const std::string& name : names) {
    if (db.ExistsImageWithName(name)) {
      bar.Advance();
      continue;
    }
    const std::string path = (fs::path(image_path) / name).string();
    const cv::Size size = ReadImageSize(path);
    RequireMatchableSize(path, size);
    const std::string key = o.single_camera ? "" : fs::path(name).parent_path().string();
    const bool share = o.single_camera || o.single_camera_per_folder;
    int64_t camera_id = -1;
    if (share && shared.count(key)) {
      camera_id = shared[key];
      const Camera& c = shared_cameras[camera_id];
      if (c.width != size.width || c.height != size.height) {
        RGM_USER_ERROR << path << ": is " << size.width << "x" << size.height << " but the shared camera is " << c.width
                       << "x" << c.height << " (images of one camera must have one size)";
      }
    } else {
      Camera camera;
      const auto exif = ReadExifFocalLengthPixels(path, size.width, size.height);
      if (!fixed_params.empty()) {
        camera = MakeCamera(model_id, size.width, size.height, 1.0);
        camera.params = fixed_params;
        camera.prior_focal_length = true;
      } else if (exif) {
        camera = MakeCamera(model_id, size.width, size.height, *exif);
        camera.prior_focal_length = true;
        ++stats.exif_focal;
      } else {
        camera = MakeCamera(model_id, size.width, size.height,
                            o.default_focal_length_factor * std::max(size.width, size.height));
      }
      camera_id = db.WriteCamera(camera);
      camera.camera_id = camera_id;
      ++stats.cameras_added;
      if (share) {
        shared[key] = camera_id;
        shared_cameras[camera_id] = camera;
      }
    }
    Image image;
    image.name = name;
    image.camera_id = camera_id;
    const int64_t image_id = db.WriteImage(image);
    if (const auto gps = ReadExifGpsPosition(path)) {
      db.WriteGpsPrior(image_id, camera_id, *gps);
      ++stats.gps_priors;
    }
    ++stats.images_added;
    bar.Advance();
  }
  transaction.Commit();
  bar.Finish();
  return stats;
}

}  // namespace rgm
