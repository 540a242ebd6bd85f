// The focal length in pixels from an image's EXIF data, as COLMAP estimates
// it: from FocalLengthIn35mmFilm, or from FocalLength and the focal-plane
// resolution. Returns nothing when the image carries neither.
#pragma once

#include <optional>
#include <string>

namespace rgm {

std::optional<double> ReadExifFocalLengthPixels(const std::string& path, int width, int height);

}  // namespace rgm
