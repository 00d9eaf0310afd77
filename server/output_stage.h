// OutputStage: what happens to a frame's mesh after reconstruction, in this order: the photometric
// refinement of its vertices (atlas/photometric_refine.h), decimation to a triangle budget
// (atlas/simplify_mesh.h), then the per-triangle atlas from the frame's device views
// (atlas/atlas_baker.h). Pipeline::ProcessFrame runs it after the mesh stage; `holocap
// export` runs it on the meshes of an existing output folder with the views rebuilt from the
// sequence, so both produce the same files.
//
// Example usage:
//   HOLOCAP_ASSIGN_OR_RETURN(OutputStage out, OutputStage::Create(registry, {.texture = true}));
//   HOLOCAP_RETURN_IF_ERROR(out.Run(views, rig, &mesh, &report.stage_ms));
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>

#include "atlas/atlas_baker.h"
#include "atlas/photometric_refine.h"
#include "calib/rig.h"
#include "core/cl/program_registry.h"
#include "core/mesh.h"
#include "core/status.h"
#include "fusion/device_views.h"

namespace holocap::server {

struct OutputOptions {
  int64_t max_triangles = 0;  // 0: no simplification
  bool texture = false;       // bake the atlas (glb and obj outputs)
  atlas::AtlasOptions atlas;
  atlas::RefineOptions refine;  // refine.enabled: every format (ply too)
  Status Validate() const;
};

class OutputStage {
 public:
  // kInvalidArgument (options), kNotFound (the registry lacks atlas::EmbeddedKernels()).
  static Result<OutputStage> Create(cl::ProgramRegistry& registry, const OutputOptions& options);

  // Refines, drops collapsed triangles (atlas::DropCollapsedTriangles), then simplifies and
  // textures `mesh` in place (nothing for an empty mesh); adds "refine", "simplify" and "atlas"
  // times to `stage_ms` and the refinement's figures to `refine` when given.
  Status Run(const fusion::DeviceViews& views, const calib::Rig& rig, TriangleMesh* mesh,
             std::map<std::string, double>* stage_ms = nullptr, atlas::RefineReport* refine = nullptr);

  const OutputOptions& options() const { return options_; }

 private:
  const cl::Context* context_ = nullptr;
  OutputOptions options_;
  std::optional<atlas::AtlasBaker> baker_;
  std::optional<atlas::PhotometricRefiner> refiner_;
  atlas::PackedAtlasViews packed_;  // the frame's views, packed once for the refiner and the baker
};

}  // namespace holocap::server
