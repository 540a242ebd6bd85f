// Pose graphs in the g2o text format (as read by g2o, GTSAM and Ceres'
// pose_graph_3d example):
//   VERTEX_SE3:QUAT id x y z qx qy qz qw      pose world_from_camera
//   EDGE_SE3:QUAT a b x y z qx qy qz qw I11 I12 .. I16 I22 .. I66
// where the edge measures pose_a^-1 * pose_b and I is the upper triangle of
// its 6x6 information matrix (translation first, then rotation).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <map>
#include <string>
#include <vector>

namespace rgm {

struct SE3 {
  Eigen::Quaterniond q = Eigen::Quaterniond::Identity();
  Eigen::Vector3d p = Eigen::Vector3d::Zero();
};

struct G2oEdge {
  int64_t from = -1, to = -1;
  SE3 measurement;  // pose_from^-1 * pose_to
  Eigen::Matrix<double, 6, 6> information = Eigen::Matrix<double, 6, 6>::Identity();
};

struct G2oGraph {
  std::map<int64_t, SE3> vertices;
  std::vector<G2oEdge> edges;
};

void WriteG2o(const G2oGraph& graph, const std::string& path);
// Throws UserError naming the file and line when it cannot be parsed.
G2oGraph ReadG2o(const std::string& path);

}  // namespace rgm
