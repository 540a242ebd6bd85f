// A rectangular courtyard whose four walls carry one and the same facade at
// one scale, and a camera loop inside it in wide steps: the repeated-facade
// case where a matcher finds many consistent matches between views of
// different walls (the half turn about the yard's vertical axis maps each
// wall, facade and all, onto the opposite one; a long wall and a short one
// share part of the facade), so that wrong pairs with many matches and a
// wrong pose reach the view graph. Each wall's doors and signs, the floor, a fountain and a few
// boxes are textured uniquely and break the symmetry, as a real courtyard's
// do.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "synth/camera.h"
#include "synth/scene.h"

namespace rgm {

struct CourtyardOptions {
  double half_length = 9.0;     // the long walls at z = +-half_width run from x = -half_length to +half_length
  double half_width = 6.5;      // the short walls at x = +-half_length; the floor at y = 1 (world up is -y)
  double wall_height = 7.0;
  double facade_repeat = 1.0;   // the facade's texture repeats this often along a long wall
  int panels_per_wall = 2;      // doors and signs of each wall's own (up to 2): what tells the walls apart
  double loop_radius = 3.5;     // cameras on a circle about the courtyard's centre
  double eye_height = 1.6;
  double aim_jitter = 0.6;      // metres of random aim, so no two views are exact turns of each other
};

// The scene: four walls with texture 0 (the facade), two panels on each
// with textures of their own, a floor, a fountain and boxes.
Scene CourtyardScene(uint32_t seed, const CourtyardOptions& options = {});

// `count` cameras on the loop, in equal steps of 360 / count degrees, each
// looking across the courtyard at the far wall (a photographer walking
// round the yard photographing the facade opposite).
std::vector<PinholeCamera> CourtyardCameras(int count, int width, int height, uint32_t seed,
                                            const CourtyardOptions& options = {});

// The half turn about the courtyard's vertical axis (world_from_world): it
// maps each wall, with its texture coordinates, onto the opposite one.
Eigen::Matrix3d CourtyardHalfTurn();

}  // namespace rgm
