// A skinned, animated glTF 2.0 asset (.gltf or .glb) as a simulator subject, loaded with tinygltf.
//
// Supported: the default scene's node hierarchy (matrix or TRS nodes), animations with LINEAR,
// STEP and CUBICSPLINE samplers on translation, rotation (slerp) and scale, skins with inverse
// bind matrices and JOINTS_0 / WEIGHTS_0 linear blend skinning, triangle primitives (indexed or
// not), and the base colour texture (the first one; primitives that use another image are coloured
// with that image's mean colour, with a warning). Morph-target ("weights") channels are ignored
// with a warning. Sparse accessors and non-triangle primitives are rejected with an error.
//
// Skinning follows the glTF specification: a skinned vertex is sum_k w_k (G_{joint_k} IBM_k) v,
// where G is a joint node's global transform; the transform of the skinned mesh's own node is
// ignored. An unskinned mesh is transformed by its node's global transform.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "capture/simulator/subject.h"
#include "core/status.h"

namespace holocap::capture {

class GltfSubject final : public Subject {
 public:
  // `animation`: "" for the first animation (the rest pose when the asset has none), an
  // animation's name, its index, or "none" for the rest pose. Errors name the file and, for a bad
  // animation, list the ones there are.
  static Result<std::unique_ptr<GltfSubject>> Load(const std::filesystem::path& path,
                                                   const std::string& animation = "");

  double duration_s() const override { return duration_s_; }
  const std::vector<std::string>& animation_names() const { return animation_names_; }

  // For tests: the raw (asset frame, unplaced) vertex positions as stored in the POSITION
  // accessors, the node globals at time `t_s` of the selected animation, the node globals of the
  // bind pose (each joint at inverse(IBM), where skinning is the identity), and the skinned
  // positions for given node globals (one 4x4 per node, asset frame).
  const std::vector<Eigen::Vector3f>& unskinned_positions() const { return base_positions_; }
  std::vector<Eigen::Matrix4d> NodeGlobalsAt(double t_s) const;
  std::vector<Eigen::Matrix4d> BindPoseNodeGlobals() const;
  void PosedPositions(const std::vector<Eigen::Matrix4d>& node_globals, std::vector<Eigen::Vector3f>* out) const;
  // Placement on the stage (world = scale * raw + offset).
  float placement_scale() const { return scale_; }

 protected:
  void RawPositionsAt(double t_s, std::vector<Eigen::Vector3f>* positions) const override;

 private:
  struct NodeRest {
    Eigen::Vector3d translation = Eigen::Vector3d::Zero();
    Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();
    Eigen::Vector3d scale = Eigen::Vector3d::Ones();
    bool has_matrix = false;
    Eigen::Matrix4d matrix = Eigen::Matrix4d::Identity();
    int parent = -1;
  };
  struct Channel {
    int node = 0;
    int path = 0;  // 0 translation, 1 rotation, 2 scale
    int interpolation = 0;  // 0 LINEAR, 1 STEP, 2 CUBICSPLINE
    std::vector<float> times;
    std::vector<float> values;  // times.size() * (3 or 4) [* 3 for CUBICSPLINE]
  };
  struct Skin {
    std::vector<int> joints;  // node indices
    std::vector<Eigen::Matrix4d> inverse_bind;
  };
  struct Part {
    int node = 0;
    int skin = -1;
    size_t first = 0, count = 0;
  };

  Status LoadModel(const std::filesystem::path& path, const std::string& animation);
  std::vector<Eigen::Matrix4d> GlobalsFromLocals(const std::vector<Eigen::Matrix4d>& locals) const;

  std::vector<NodeRest> nodes_;
  std::vector<int> topo_order_;  // parents before children
  std::vector<Channel> channels_;
  std::vector<Skin> skins_;
  std::vector<Part> parts_;
  std::vector<Eigen::Vector3f> base_positions_;
  std::vector<Eigen::Vector4i> joints_;   // indices into the part's skin joint list
  std::vector<Eigen::Vector4f> weights_;  // normalised to sum 1
  std::vector<std::string> animation_names_;
  double duration_s_ = 0;
};

}  // namespace holocap::capture
