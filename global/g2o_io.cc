#include "global/g2o_io.h"

#include <fstream>
#include <iomanip>
#include <sstream>

#include "util/logging.h"

namespace rgm {
namespace {

void WritePose(std::ostream& out, const SE3& T) {
  const Eigen::Quaterniond q = T.q.normalized();
  out << T.p.x() << ' ' << T.p.y() << ' ' << T.p.z() << ' ' << q.x() << ' ' << q.y() << ' ' << q.z() << ' ' << q.w();
}

bool ReadPose(std::istream& in, SE3* T) {
  double x, y, z, qx, qy, qz, qw;
  if (!(in >> x >> y >> z >> qx >> qy >> qz >> qw)) return false;
  T->p = Eigen::Vector3d(x, y, z);
  T->q = Eigen::Quaterniond(qw, qx, qy, qz);
  return T->q.norm() > 0;
}

}  // namespace

void WriteG2o(const G2oGraph& graph, const std::string& path) {
  std::ofstream out(path);
  if (!out) RGM_USER_ERROR << path << ": cannot write the pose graph";
  out << std::setprecision(17);
  for (const auto& [id, T] : graph.vertices) {
    out << "VERTEX_SE3:QUAT " << id << ' ';
    WritePose(out, T);
    out << '\n';
  }
  for (const auto& e : graph.edges) {
    out << "EDGE_SE3:QUAT " << e.from << ' ' << e.to << ' ';
    WritePose(out, e.measurement);
    for (int r = 0; r < 6; ++r)
      for (int c = r; c < 6; ++c) out << ' ' << e.information(r, c);
    out << '\n';
  }
  if (!out) RGM_USER_ERROR << path << ": write failed";
}

G2oGraph ReadG2o(const std::string& path) {
  std::ifstream in(path);
  if (!in) RGM_USER_ERROR << path << ": cannot open the pose graph";
  G2oGraph graph;
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    std::istringstream s(line);
    std::string tag;
    if (!(s >> tag) || tag[0] == '#') continue;
    if (tag == "VERTEX_SE3:QUAT") {
      int64_t id;
      SE3 T;
      if (!(s >> id) || !ReadPose(s, &T)) RGM_USER_ERROR << path << ":" << number << ": bad VERTEX_SE3:QUAT line";
      graph.vertices[id] = T;
    } else if (tag == "EDGE_SE3:QUAT") {
      G2oEdge e;
      if (!(s >> e.from >> e.to) || !ReadPose(s, &e.measurement)) {
        RGM_USER_ERROR << path << ":" << number << ": bad EDGE_SE3:QUAT line";
      }
      for (int r = 0; r < 6; ++r) {
        for (int c = r; c < 6; ++c) {
          if (!(s >> e.information(r, c))) {
            RGM_USER_ERROR << path << ":" << number << ": EDGE_SE3:QUAT needs 21 information entries";
          }
          e.information(c, r) = e.information(r, c);
        }
      }
      graph.edges.push_back(e);
    } else {
      RGM_USER_ERROR << path << ":" << number << ": unknown record " << tag
                     << " (only VERTEX_SE3:QUAT and EDGE_SE3:QUAT are read)";
    }
  }
  return graph;
}

}  // namespace rgm
