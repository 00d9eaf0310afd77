// A static PLY or OBJ mesh driven by a procedural motion: the simulator's tracker stress tests.
//
// The mesh is first placed on the stage like every subject (largest side 1.75 m, on the floor,
// centred; subject.h), then moved; H below is its height. All motions are periodic.
//   bend     Barr bend in the x-y plane about the floor: total bend angle 0.8 rad·sin(2πt/2 s)
//   twist    rotation about +y growing with height: 1.0 rad·(y/H)·sin(2πt/2 s)
//   bulge    radial (x-z) swelling around mid-height: 1 + 0.25·sin²(πt/1 s)·exp(-((y-H/2)/(0.2H))²)
//   fast     the part above 0.55H swings about a z axis at 0.55H by 0.6 rad·sin(2π·1.5 Hz·t),
//            blended over [0.5H, 0.6H]: its top moves at up to ~4.5 m/s (≥ 1.5 m/s at 30 fps)
//   contact  two copies (largest side 0.9 m, the second mirrored in x) approach, touch (a 5 mm
//            overlap of their bounding boxes at t = 1 s), then separate to a 0.4 m gap; period 2 s
//   spin     a whole-body rotation about +y, one turn per 3 s
//   rigid    rotation about +y (one turn per 4 s) plus a 0.3 m circle on the floor and a 0.2 rad
//            rocking about x
// Vertex colours are a smooth procedural pattern of the rest position, so colour is trackable.
//
// OBJ is read by a small hand-written parser (v and f records; faces fan-triangulated): OpenMesh
// would rebuild a half-edge mesh and may drop non-manifold faces, changing the vertex and face
// lists that ground truth must keep. PLY is read with core/ply_io.h.
#pragma once

#include <Eigen/Core>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "capture/simulator/subject.h"
#include "core/mesh.h"
#include "core/status.h"

namespace holocap::capture {

enum class ProceduralMotion { kBend, kTwist, kBulge, kFast, kContact, kSpin, kRigid };

// "bend" → kBend, ...; kInvalidArgument listing the motions for anything else.
Result<ProceduralMotion> ParseProceduralMotion(const std::string& name);
const char* ProceduralMotionName(ProceduralMotion motion);

// Reads the vertices and faces of an OBJ file. kNotFound for a missing file; kInvalidArgument
// naming the line for a malformed record or an index out of range.
Result<TriangleMesh> ReadObj(const std::string& path);

class MeshSubject final : public Subject {
 public:
  // PLY or OBJ by extension.
  static Result<std::unique_ptr<MeshSubject>> Load(const std::filesystem::path& path, ProceduralMotion motion);
  // From an in-memory mesh (tests).
  static Result<std::unique_ptr<MeshSubject>> FromMesh(const TriangleMesh& mesh, ProceduralMotion motion,
                                                       const std::string& name);

  double duration_s() const override;
  ProceduralMotion motion() const { return motion_; }
  // For kContact: vertices [0, part_size) are the first copy, the rest the second.
  size_t part_size() const { return part_size_; }

 protected:
  void RawPositionsAt(double t_s, std::vector<Eigen::Vector3f>* positions) const override;

 private:
  Status Init(const TriangleMesh& mesh, ProceduralMotion motion);

  ProceduralMotion motion_ = ProceduralMotion::kSpin;
  std::vector<Eigen::Vector3f> rest_;  // placed on the stage, metres (for kContact: one copy, 0.9 m)
  float height_ = 1.75f;
  float half_width_ = 0;  // kContact: half the copy's x extent
  size_t part_size_ = 0;
};

}  // namespace holocap::capture
