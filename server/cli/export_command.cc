// `holocap export --sequence SEQ --meshes OUT --format glb|obj|ply --out DIR [--texture on|off]
// [--refine on|off] [--max-triangles N] [--config FILE] [--set KEY=VALUE]`: converts a
// reconstruction output folder to another format. The meshes (ply or obj) are read back, and the
// output stage of the pipeline (server/output_stage.h: simplification, then the per-triangle atlas
// from the frame's views rebuilt from SEQ) runs on them, so `reconstruct --format ply` followed by
// `export --format glb` writes the same textured GLB as `reconstruct --format glb`. The
// photometric refinement is off unless --refine on: reconstruct already refined the meshes, and a
// second pass would move them again. DIR gets mesh/NNNNNN.<ext> and
// manifest.json; each file is replaced atomically, the manifest after every frame.
#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <cstdio>
#include <filesystem>

#include "atlas/atlas_kernels.h"
#include "atlas/glb_writer.h"
#include "atlas/obj_reader.h"
#include "atlas/obj_writer.h"
#include "capture/sequence.h"
#include "core/config.h"
#include "core/mesh_manifest.h"
#include "core/ply_io.h"
#include "core/progress.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/fusion_kernels.h"
#include "server/cli/command.h"
#include "server/output_stage.h"
#include "server/pipeline.h"

namespace holocap::server {
namespace {

namespace fs = std::filesystem;

class ExportCommand final : public Command {
 public:
  explicit ExportCommand(CLI::App& app)
      : Command(app.add_subcommand("export", "Convert a reconstruction output folder (ply/obj meshes) to glb, obj or "
                                             "ply, re-texturing from the sequence")) {
    subcommand_->add_option("--sequence", sequence_, "The sequence the meshes were reconstructed from")->required();
    subcommand_->add_option("--meshes", meshes_, "Reconstruction output folder holding manifest.json")->required();
    subcommand_->add_option("--format", format_, "Mesh file format to write")
        ->required()
        ->check(CLI::IsMember({"ply", "obj", "glb"}));
    subcommand_->add_option("--out", out_, "Folder to write (mesh/ and manifest.json)")->required();
    subcommand_->add_option("--texture", texture_, "Per-triangle atlas for glb and obj (on by default)")
        ->check(CLI::IsMember({"on", "off"}));
    subcommand_->add_option("--refine", refine_,
                            "Refine the vertices photometrically (atlas/photometric_refine.h) before texturing; off by "
                            "default because reconstruct already refined its meshes (config refine.enabled)")
        ->check(CLI::IsMember({"on", "off"}))
        ->capture_default_str();
    subcommand_->add_option("--max-triangles", max_triangles_, "Simplify to at most this many triangles (0: keep all)");
    subcommand_->add_option("--config", config_, "Reconstruct config YAML (its views, output and atlas sections apply)");
    subcommand_->add_option("--set", overrides_, "Override a config key, e.g. --set atlas.square_texels=6");
  }

  Status Run(const GlobalOptions& global) override {
    HOLOCAP_ASSIGN_OR_RETURN(auto reader, capture::SequenceReader::Open(sequence_));
    const fs::path manifest_path = fs::path(meshes_) / "manifest.json";
    HOLOCAP_ASSIGN_OR_RETURN(MeshManifest in, ReadMeshManifest(manifest_path.string()));
    if (fs::weakly_canonical(fs::path(out_)) == fs::weakly_canonical(fs::path(meshes_)))
      return InvalidArgumentError(fmt::format("--out {}: must differ from --meshes (the input stays untouched)", out_));
    Result<Config> config = config_.empty() ? Config::Parse("{}", "(defaults)") : Config::Load(config_);
    HOLOCAP_RETURN_IF_ERROR(config.status());
    HOLOCAP_RETURN_IF_ERROR(
        config->ApplyOverride(fmt::format("output.texture={}", format_ != "ply" && texture_ == "on" ? "true" : "false")));
    if (max_triangles_ >= 0)
      HOLOCAP_RETURN_IF_ERROR(config->ApplyOverride(fmt::format("output.max_triangles={}", max_triangles_)));
    HOLOCAP_RETURN_IF_ERROR(config->ApplyOverride(fmt::format("refine.enabled={}", refine_ == "on" ? "true" : "false")));
    for (const std::string& o : overrides_) HOLOCAP_RETURN_IF_ERROR(config->ApplyOverride(o));
    HOLOCAP_ASSIGN_OR_RETURN(ReconstructOptions options, ParseReconstructOptions(config->root()));

    std::error_code ec;
    fs::create_directories(fs::path(out_) / "mesh", ec);
    if (ec) return DataLossError(fmt::format("{}: cannot create the output folder: {}", out_, ec.message()));
    HOLOCAP_ASSIGN_OR_RETURN(cl::Context ctx, cl::Context::Create({.device_index = global.device}));
    HOLOCAP_ASSIGN_OR_RETURN(auto registry,
                             cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(), fusion::EmbeddedKernels(),
                                                               atlas::EmbeddedKernels()}));
    HOLOCAP_ASSIGN_OR_RETURN(OutputStage stage, OutputStage::Create(*registry, options.output));
    fusion::DeviceViews views;
    MeshManifest out;
    out.fps = in.fps;
    Progress progress("export", static_cast<int64_t>(in.frames.size()));
    int64_t done = 0;
    for (size_t i = 0; i < in.frames.size(); ++i) {
      const MeshManifestFrame& entry = in.frames[i];
      const fs::path src = fs::path(meshes_) / entry.file;
      const std::string ext = src.extension().string();
      Result<TriangleMesh> mesh = ext == ".ply"   ? ReadPly(src.string())
                                  : ext == ".obj" ? atlas::ReadTexturedObj(src.string())
                                                  : Result<TriangleMesh>(InvalidArgumentError(fmt::format(
                                                        "{}: export reads .ply and .obj meshes (reconstruct with "
                                                        "--format ply or obj to keep a convertible master)",
                                                        src.string())));
      if (!mesh.ok()) return mesh.status().WithContext(fmt::format("{}: frames[{}].file", manifest_path.string(), i));
      mesh->corner_uvs.clear();
      mesh->texture = ColorImage();
      if (stage.options().texture || stage.options().refine.enabled) {
        Result<capture::FrameSet> set = reader->ReadFrameSet(entry.frame);
        if (!set.ok())
          return set.status().WithContext(
              fmt::format("{}: frames[{}].frame {} in {}", manifest_path.string(), i, entry.frame, sequence_));
        HOLOCAP_RETURN_IF_ERROR(fusion::BuildViews(*registry, *set, reader->rig(), options.views, &views)
                                    .WithContext(fmt::format("frame {}", entry.frame)));
      }
      HOLOCAP_RETURN_IF_ERROR(stage.Run(views, reader->rig(), &*mesh).WithContext(fmt::format("frame {}", entry.frame)));
      const std::string file = fmt::format("mesh/{:06d}.{}", entry.frame, format_);
      const std::string path = (fs::path(out_) / file).string();
      const Status w = format_ == "obj"   ? atlas::WriteTexturedObj(*mesh, path)
                       : format_ == "glb" ? atlas::WriteDracoGlb(*mesh, path, {})
                                          : WritePly(*mesh, path);
      HOLOCAP_RETURN_IF_ERROR(w.WithContext(fmt::format("frame {}: writing {}", entry.frame, path)));
      out.frames.push_back({entry.frame, file});
      HOLOCAP_RETURN_IF_ERROR(WriteMeshManifest(out, (fs::path(out_) / "manifest.json").string()));
      progress.Update(++done, "");
    }
    progress.Finish();
    std::printf("export: %zu frames of %s -> %s/{manifest.json,mesh/} (%s)\n", out.frames.size(), meshes_.c_str(),
                out_.c_str(), format_.c_str());
    return OkStatus();
  }

 private:
  std::string sequence_, meshes_, format_, out_, texture_ = "on", refine_ = "off", config_;
  int64_t max_triangles_ = -1;
  std::vector<std::string> overrides_;
};

}  // namespace

std::unique_ptr<Command> AddExportCommand(CLI::App& app) { return std::make_unique<ExportCommand>(app); }

}  // namespace holocap::server
