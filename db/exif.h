// The focal length in pixels from an image's EXIF data, as COLMAP estimates
// it: from FocalLengthIn35mmFilm, or from FocalLength and the focal-plane
// resolution. Returns nothing when the image carries neither.
#pragma once

#include <Eigen/Core>
#include <optional>
#include <string>

namespace rgm {

std::optional<double> ReadExifFocalLengthPixels(const std::string& path, int width, int height);

// The GPS position in an image's EXIF data as COLMAP reads it: (latitude,
// longitude, altitude) in degrees and metres, south, west and below sea
// level negative. Nothing unless all three are there.
std::optional<Eigen::Vector3d> ReadExifGpsPosition(const std::string& path);

}  // namespace rgm
