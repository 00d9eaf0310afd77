// OutputStage: see output_stage.h.
#include "server/output_stage.h"

#include <fmt/format.h>

#include "atlas/simplify_mesh.h"
#include "server/stage_timer.h"

namespace holocap::server {

Status OutputOptions::Validate() const {
  if (max_triangles != 0 && max_triangles < 4)
    return InvalidArgumentError(fmt::format("output.max_triangles = {}: must be 0 (off) or >= 4", max_triangles));
  HOLOCAP_RETURN_IF_ERROR(refine.Validate());
  return atlas.Validate();
}

Result<OutputStage> OutputStage::Create(cl::ProgramRegistry& registry, const OutputOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  OutputStage s;
  s.context_ = &registry.context();
  s.options_ = options;
  if (options.texture) {
    HOLOCAP_ASSIGN_OR_RETURN(atlas::AtlasBaker baker, atlas::AtlasBaker::Create(registry, options.atlas));
    s.baker_ = std::move(baker);
  }
  if (options.refine.enabled) {
    HOLOCAP_ASSIGN_OR_RETURN(atlas::PhotometricRefiner refiner, atlas::PhotometricRefiner::Create(registry, options.refine));
    s.refiner_ = std::move(refiner);
  }
  if (s.baker_ || s.refiner_) {
    HOLOCAP_ASSIGN_OR_RETURN(s.packed_, atlas::PackedAtlasViews::Create(registry));
  }
  return s;
}

Status OutputStage::Run(const fusion::DeviceViews& views, const calib::Rig& rig, TriangleMesh* mesh,
                        std::map<std::string, double>* stage_ms, atlas::RefineReport* refine) {
  if (mesh == nullptr) return InvalidArgumentError("OutputStage::Run: `mesh` is null");
  if (mesh->triangles.empty()) return OkStatus();
  std::map<std::string, double> local;
  StageTimer timer(*context_, stage_ms != nullptr ? stage_ms : &local);
  // The views are packed once (depth and RGBA colour on the device) for both the refiner and the baker.
  if (refiner_ || baker_)
    HOLOCAP_RETURN_IF_ERROR(packed_.Pack(views, rig, "OutputStage::Run").WithContext(refiner_ ? "refine" : "atlas"));
  if (refiner_) {
    HOLOCAP_RETURN_IF_ERROR(refiner_->Refine(packed_, mesh, refine).WithContext("refine"));
    HOLOCAP_RETURN_IF_ERROR(timer.Mark("refine"));
  }
  if (options_.max_triangles > 0) {
    HOLOCAP_RETURN_IF_ERROR(atlas::SimplifyMesh(options_.max_triangles, mesh));
    HOLOCAP_RETURN_IF_ERROR(timer.Mark("simplify"));
  }
  // Collapsed triangles would vanish in Draco (GLB, the stream) and leave counts that disagree;
  // after the decimation, which can keep or form them from vertices at equal positions.
  atlas::DropCollapsedTriangles(mesh);
  if (mesh->triangles.empty()) return OkStatus();
  if (baker_) {
    HOLOCAP_RETURN_IF_ERROR(baker_->Bake(packed_, mesh).WithContext("atlas"));
    HOLOCAP_RETURN_IF_ERROR(timer.Mark("atlas"));
  }
  return OkStatus();
}

}  // namespace holocap::server
