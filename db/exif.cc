#include "db/exif.h"

#include <libexif/exif-data.h>

#include <algorithm>
#include <cctype>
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

// A GPS entry: the tag's rationals (degrees, minutes, seconds; or one
// value) summed in their units, or the first character of an ASCII tag.
ExifEntry* GpsEntry(ExifData* data, ExifTag tag) {
  return data->ifd[EXIF_IFD_GPS] ? exif_content_get_entry(data->ifd[EXIF_IFD_GPS], tag) : nullptr;
}

std::optional<double> GpsValue(ExifData* data, ExifTag tag) {
  ExifEntry* entry = GpsEntry(data, tag);
  if (!entry || entry->format != EXIF_FORMAT_RATIONAL || entry->components < 1) return std::nullopt;
  const ExifByteOrder order = exif_data_get_byte_order(data);
  double value = 0, unit = 1;
  for (unsigned long i = 0; i < std::min<unsigned long>(entry->components, 3); ++i) {
    const ExifRational r = exif_get_rational(entry->data + 8 * i, order);
    if (r.denominator == 0) return std::nullopt;
    value += static_cast<double>(r.numerator) / r.denominator / unit;
    unit *= 60;
  }
  return value;
}

char GpsReference(ExifData* data, ExifTag tag) {
  ExifEntry* entry = GpsEntry(data, tag);
  if (!entry || entry->size < 1) return 0;
  if (entry->format == EXIF_FORMAT_BYTE) return static_cast<char>(entry->data[0]);  // altitude: 0 above, 1 below
  return static_cast<char>(std::tolower(entry->data[0]));
}

}  // namespace

std::optional<Eigen::Vector3d> ReadExifGpsPosition(const std::string& path) {
  ExifData* data = exif_data_new_from_file(path.c_str());
  if (!data) return std::nullopt;
  const auto latitude = GpsValue(data, static_cast<ExifTag>(EXIF_TAG_GPS_LATITUDE));
  const auto longitude = GpsValue(data, static_cast<ExifTag>(EXIF_TAG_GPS_LONGITUDE));
  const auto altitude = GpsValue(data, static_cast<ExifTag>(EXIF_TAG_GPS_ALTITUDE));
  std::optional<Eigen::Vector3d> position;
  if (latitude && longitude && altitude) {
    position = Eigen::Vector3d(*latitude, *longitude, *altitude);
    if (GpsReference(data, static_cast<ExifTag>(EXIF_TAG_GPS_LATITUDE_REF)) == 's') position->x() *= -1;
    if (GpsReference(data, static_cast<ExifTag>(EXIF_TAG_GPS_LONGITUDE_REF)) == 'w') position->y() *= -1;
    if (GpsReference(data, static_cast<ExifTag>(EXIF_TAG_GPS_ALTITUDE_REF)) == 1) position->z() *= -1;
  }
  exif_data_unref(data);
  return position;
}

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
