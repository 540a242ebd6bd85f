#include "db/exif.h"

#include <libexif/exif-data.h>

#include <algorithm>
#include <cmath>

namespace rgm {
namespace {

std::optional<double> Rational(ExifData* data, ExifTag tag) {
  ExifEntry* entry = exif_data_get_entry(data, tag);
  if (!entry || entry->components < 1) return std::nullopt;
  const ExifByteOrder order = exif_data_get_byte_order(data);
  if (entry->format == EXIF_FORMAT_RATIONAL) {
    const ExifRational r = exif_get_rational(entry->data, order);
    if (r.denominator == 0) return std::nullopt;
    return static_cast<double>(r.numerator) / r.denominator;
  }
  if (entry->format == EXIF_FORMAT_SHORT) return static_cast<double>(exif_get_short(entry->data, order));
  if (entry->format == EXIF_FORMAT_LONG) return static_cast<double>(exif_get_long(entry->data, order));
  return std::nullopt;
}

}  // namespace

std::optional<double> ReadExifFocalLengthPixels(const std::string& path, int width, int height) {
  ExifData* data = exif_data_new_from_file(path.c_str());
  if (!data) return std::nullopt;
  const double max_size = std::max(width, height);
  std::optional<double> result;
  const auto f35 = Rational(data, EXIF_TAG_FOCAL_LENGTH_IN_35MM_FILM);
  if (f35 && *f35 > 0) {
    result = max_size * *f35 / 35.0;
  } else {
    const auto f_mm = Rational(data, EXIF_TAG_FOCAL_LENGTH);
    const auto res_x = Rational(data, EXIF_TAG_FOCAL_PLANE_X_RESOLUTION);
    const auto unit = Rational(data, EXIF_TAG_FOCAL_PLANE_RESOLUTION_UNIT);
    const auto pixel_x = Rational(data, EXIF_TAG_PIXEL_X_DIMENSION);
    if (f_mm && *f_mm > 0 && res_x && *res_x > 0) {
      // Units: 2 = inch, 3 = cm, 4 = mm, 5 = um (as COLMAP).
      double mm_per_unit = 25.4;
      if (unit) {
        const int u = static_cast<int>(*unit);
        mm_per_unit = u == 3 ? 10.0 : u == 4 ? 1.0 : u == 5 ? 1e-3 : 25.4;
      }
      // Resolution refers to the sensor's full pixel width, which may differ
      // from this (resized) image: scale with PixelXDimension when known.
      const double sensor_px = pixel_x && *pixel_x > 0 ? *pixel_x : width;
      const double pixels_per_mm = *res_x / mm_per_unit;
      const double f_px_sensor = *f_mm * pixels_per_mm;
      result = f_px_sensor * width / sensor_px;
    }
  }
  exif_data_unref(data);
  if (result && (!std::isfinite(*result) || *result <= 0)) return std::nullopt;
  return result;
}

}  // namespace rgm
