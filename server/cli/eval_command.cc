// `holocap eval --sequence SEQ --meshes OUT [--json FILE] [--samples N] [--trajectory FILE]`:
// scores a reconstruction output folder against a sequence's ground truth (docs/formats.md).
//   accuracy:     N points sampled uniformly on each output mesh → distance to the GT surface;
//   completeness: N points sampled on the GT surface → fraction within 5 mm and 10 mm of the output;
//                 for a fixed rig, also split into the GT surface some depth camera observes
//                 (capture/simulator/surface_visibility.h) and the part none does;
//   trajectory:   with --trajectory and SEQ/groundtruth/trajectory.txt, ATE RMSE and RPE.
#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>

#include "atlas/mesh_renderer.h"
#include "atlas/obj_reader.h"
#include "capture/image_io.h"
#include "capture/sequence.h"
#include "capture/simulator/surface_visibility.h"
#include "core/mesh_manifest.h"
#include "core/part_metrics.h"
#include "core/ply_io.h"
#include "core/surface_metrics.h"
#include "core/winding_number.h"
#include "core/trajectory.h"
#include "server/cli/command.h"
#include "core/file_io.h"

namespace holocap::server {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

json MetricsJson(const SurfaceMetrics& m) {
  return {{"accuracy_mm",
           {{"mean", m.accuracy_mean_mm},
            {"rms", m.accuracy_rms_mm},
            {"median", m.accuracy_median_mm},
            {"p95", m.accuracy_p95_mm},
            {"p99_9", m.accuracy_p999_mm},
            {"max", m.accuracy_max_mm},
            {"samples", m.accuracy_samples}}},
          {"completeness",
           {{"within_5mm", m.completeness_5mm},
            {"within_10mm", m.completeness_10mm},
            {"samples", m.completeness_samples}}}};
}

std::string TableRow(const std::string& label, const SurfaceMetrics& m) {
  return fmt::format("{:>8} {:>10.3f} {:>10.3f} {:>10.3f} {:>10.3f} {:>9.2f}% {:>9.2f}%\n", label,
                     m.accuracy_mean_mm, m.accuracy_rms_mm, m.accuracy_median_mm, m.accuracy_p95_mm,
                     100 * m.completeness_5mm, 100 * m.completeness_10mm);
}

// An output mesh by extension: binary PLY (vertex colour) or OBJ (+ MTL + PNG atlas).
Result<TriangleMesh> ReadOutputMesh(const fs::path& path) {
  const std::string ext = path.extension().string();
  if (ext == ".ply") return ReadPly(path.string());
  if (ext == ".obj") return atlas::ReadTexturedObj(path.string());
  return InvalidArgumentError(fmt::format(
      "{}: eval reads .ply and .obj meshes; for glb output run `holocap export --sequence SEQ --meshes OUT "
      "--format obj --out DIR` (or reconstruct with --format obj)",
      path.string()));
}

// Texture quality on the held-out views (SEQ/groundtruth/heldout): each output mesh rendered from
// each held-out camera, with its atlas and with its vertex colours, against the noise-free ground
// truth over the pixels that are subject in the ground truth and covered by the output.
struct ColorScore {
  double texture_se = 0, vertex_se = 0;  // Σ squared error, 3 channels
  double interior_texture_se = 0, interior_vertex_se = 0;  // the same ≥ 3 px inside the silhouette
  int64_t interior_pixels = 0;
  int64_t pixels = 0, mask_pixels = 0;
  int views = 0;
  bool textured = true;
};

// |a - b| per channel, scaled by 4 and clamped (an error of 64 levels reads white), black outside the mask.
ColorImage ErrorImage(const ColorImage& a, const ColorImage& b, const Mask& mask) {
  ColorImage e(a.width(), a.height());
  auto diff = [](uint8_t p, uint8_t q) { return static_cast<uint8_t>(std::min(255, 4 * std::abs(int(p) - int(q)))); };
  for (size_t i = 0; i < mask.size(); ++i) {
    if (!mask.data()[i]) continue;
    const Rgb8 &p = a.data()[i], &q = b.data()[i];
    e.data()[i] = {diff(p.r, q.r), diff(p.g, q.g), diff(p.b, q.b)};
  }
  return e;
}

Status ScoreColor(const capture::SequenceReader& heldout, int64_t frame, const TriangleMesh& mesh, int supersample,
                  const std::filesystem::path& images_dir, ColorScore* total, json* frame_json) {
  HOLOCAP_ASSIGN_OR_RETURN(capture::FrameSet set, heldout.ReadFrameSet(frame));
  ColorScore score;
  score.textured = mesh.textured();
  for (const capture::Frame& f : set.frames) {
    const calib::Sensor& s = heldout.rig().sensors[f.sensor_index];
    if (f.color.empty() || f.mask.empty())
      return DataLossError(fmt::format("held-out view {} of frame {} has no colour or mask", s.id, frame));
    ColorImage vc, tex;
    Mask covered;
    HOLOCAP_RETURN_IF_ERROR(atlas::RenderMeshColors(mesh, s.color, s.world_T_color(), {.supersample = supersample},
                                                    &vc, score.textured ? &tex : nullptr, &covered));
    Mask both(covered.width(), covered.height(), 0), inner(covered.width(), covered.height(), 0);
    for (size_t i = 0; i < both.size(); ++i) {
      score.mask_pixels += f.mask.data()[i] != 0;
      both.data()[i] = covered.data()[i] && f.mask.data()[i] ? 255 : 0;
    }
    // Interior: subject pixels with no background within 3 px (a 7×7 window), where the score is
    // the texture's alone, not the silhouette's geometry.
    for (int y = 3; y + 3 < both.height(); ++y)
      for (int x = 3; x + 3 < both.width(); ++x) {
        bool all = true;
        for (int dy = -3; dy <= 3 && all; ++dy)
          for (int dx = -3; dx <= 3 && all; ++dx) all = f.mask.at(x + dx, y + dy) != 0;
        inner.at(x, y) = all && covered.at(x, y) ? 255 : 0;
      }
    if (!images_dir.empty()) {
      // What the score saw, for a person to look at: the ground truth, both renders, and their errors.
      const std::filesystem::path stem = images_dir / fmt::format("{:06d}_{}", frame, s.id);
      HOLOCAP_RETURN_IF_ERROR(capture::WriteColorImage(f.color, stem.string() + "_truth.png"));
      HOLOCAP_RETURN_IF_ERROR(capture::WriteMaskPng(both, stem.string() + "_scored.png"));
      HOLOCAP_RETURN_IF_ERROR(capture::WriteColorImage(vc, stem.string() + "_vertex.png"));
      HOLOCAP_RETURN_IF_ERROR(capture::WriteColorImage(ErrorImage(vc, f.color, both), stem.string() + "_vertex_error.png"));
      if (score.textured) {
        HOLOCAP_RETURN_IF_ERROR(capture::WriteColorImage(tex, stem.string() + "_atlas.png"));
        HOLOCAP_RETURN_IF_ERROR(
            capture::WriteColorImage(ErrorImage(tex, f.color, both), stem.string() + "_atlas_error.png"));
      }
    }
    if (Result<atlas::PsnrResult> iv = atlas::MaskedPsnr(vc, f.color, inner); iv.ok()) {
      score.interior_vertex_se += iv->mse * 3 * iv->pixels;
      score.interior_pixels += iv->pixels;
      if (score.textured) {
        HOLOCAP_ASSIGN_OR_RETURN(atlas::PsnrResult it, atlas::MaskedPsnr(tex, f.color, inner));
        score.interior_texture_se += it.mse * 3 * it.pixels;
      }
    }
    Result<atlas::PsnrResult> pv = atlas::MaskedPsnr(vc, f.color, both);
    if (!pv.ok()) continue;  // the output covers none of the subject in this view
    score.vertex_se += pv->mse * 3 * pv->pixels;
    score.pixels += pv->pixels;
    if (score.textured) {
      HOLOCAP_ASSIGN_OR_RETURN(atlas::PsnrResult pt, atlas::MaskedPsnr(tex, f.color, both));
      score.texture_se += pt.mse * 3 * pt.pixels;
    }
    ++score.views;
  }
  auto psnr = [](double se, int64_t n) { return n > 0 && se > 0 ? 10 * std::log10(255.0 * 255.0 * 3 * n / se) : 0.0; };
  (*frame_json)["color"] = {{"vertex_psnr_db", psnr(score.vertex_se, score.pixels)},
                            {"texture_psnr_db", score.textured ? json(psnr(score.texture_se, score.pixels)) : json()},
                            {"pixels", score.pixels},
                            {"coverage", score.mask_pixels > 0 ? double(score.pixels) / score.mask_pixels : 0.0}};
  total->texture_se += score.texture_se;
  total->interior_texture_se += score.interior_texture_se;
  total->interior_vertex_se += score.interior_vertex_se;
  total->interior_pixels += score.interior_pixels;
  total->vertex_se += score.vertex_se;
  total->pixels += score.pixels;
  total->mask_pixels += score.mask_pixels;
  total->views += score.views;
  total->textured = total->textured && score.textured;
  return OkStatus();
}

// GT surface buried inside the subject's own solid (SurfaceBuried: 1 mm out along the surface is
// still inside the GT mesh): where a skinned arm passes into the torso, the torso's side inside the
// arm bounds no air, so no camera can see it and no reconstruction of the subject's surface has it.
// Completeness is scored on the rest, the subject's outer surface; the buried share and the
// completeness that counts it too are reported beside it.
constexpr double kBuriedOffsetM = 0.001;

// The completeness distances of the GT samples with keep[i] == want (accuracy untouched).
SurfaceDistances SplitCompleteness(const SurfaceDistances& d, const std::vector<bool>& keep, bool want) {
  SurfaceDistances out;
  out.accuracy_m = d.accuracy_m;
  out.accuracy_gt_triangle = d.accuracy_gt_triangle;
  for (size_t i = 0; i < d.completeness_m.size(); ++i) {
    if (keep[i] != want) continue;
    out.completeness_m.push_back(d.completeness_m[i]);
    out.completeness_points.push_back(d.completeness_points[i]);
    out.completeness_gt_triangle.push_back(d.completeness_gt_triangle[i]);
  }
  return out;
}

json BuriedJson(const SurfaceDistances& outer, const SurfaceDistances& buried, const SurfaceDistances& all) {
  const SurfaceMetrics b = SummarizeSurfaceDistances(buried), a = SummarizeSurfaceDistances(all);
  const double total = static_cast<double>(outer.completeness_m.size() + buried.completeness_m.size());
  return {{"fraction_of_surface", total > 0 ? buried.completeness_m.size() / total : 0.0},
          {"offset_mm", 1000 * kBuriedOffsetM},
          {"samples", b.completeness_samples},
          {"within_5mm", b.completeness_5mm},
          {"with_buried_within_5mm", a.completeness_5mm},
          {"with_buried_within_10mm", a.completeness_10mm}};
}

// The completeness distances of the GT samples that `seen` marks observed (or not).
SurfaceDistances SelectCompleteness(const SurfaceDistances& d, const std::vector<uint8_t>& seen, bool observed) {
  SurfaceDistances out;
  for (size_t i = 0; i < d.completeness_m.size(); ++i)
    if ((seen[i] > 0) == observed) out.completeness_m.push_back(d.completeness_m[i]);
  return out;
}

json ObservedJson(const SurfaceDistances& observed, const SurfaceDistances& unobserved) {
  const SurfaceMetrics o = SummarizeSurfaceDistances(observed), u = SummarizeSurfaceDistances(unobserved);
  const double total = static_cast<double>(o.completeness_samples + u.completeness_samples);
  return {{"fraction_of_surface", total > 0 ? o.completeness_samples / total : 0.0},
          {"within_5mm", o.completeness_5mm},
          {"within_10mm", o.completeness_10mm},
          {"samples", o.completeness_samples},
          {"unobserved_within_5mm", u.completeness_5mm},
          {"unobserved_samples", u.completeness_samples}};
}

Status WriteTextAtomically(const std::string& path, const std::string& text) {
  return WriteFileAtomically(path, text).WithContext("--json");
}

class EvalCommand final : public Command {
 public:
  explicit EvalCommand(CLI::App& app)
      : Command(app.add_subcommand("eval", "Score reconstructed meshes against a sequence's ground truth")) {
    subcommand_->add_option("--sequence", sequence_, "Sequence folder with groundtruth/mesh/NNNNNN.ply")
        ->required();
    // At least one of --meshes and --trajectory (CLI11 reports neither as a usage error, exit 2).
    CLI::Option_group* inputs = subcommand_->add_option_group("inputs", "What to evaluate (one or both)");
    inputs->add_option("--meshes", meshes_, "Reconstruction output folder holding manifest.json");
    inputs->add_option("--trajectory", trajectory_,
                       "Estimated sensor trajectory (TUM) to compare with groundtruth/trajectory.txt");
    inputs->require_option(1, 2);
    subcommand_->add_option("--json", json_path_, "Also write the results as JSON to this file");
    subcommand_->add_option("--samples", samples_, "Points sampled on each mesh per frame")
        ->check(CLI::PositiveNumber)
        ->capture_default_str();
    subcommand_->add_option("--seed", seed_, "Sampling seed")->capture_default_str();
    subcommand_->add_option("--curvature-quantile", curvature_quantile_,
                            "GT triangles at or above this quantile of curvature form the high-curvature region "
                            "(reported separately)")
        ->capture_default_str()
        ->check(CLI::Range(0.0, 1.0));
    subcommand_->add_flag("--color", color_,
                          "Also score colour: PSNR of the output (atlas and vertex colour) on the held-out views in "
                          "SEQ/groundtruth/heldout (holocap simulate --heldout-views N)");
    subcommand_->add_option("--color-images", color_images_,
                            "With --color, write each held-out view's ground truth, atlas and vertex-colour renders, "
                            "their error images (|error| x 4) and the scored pixels to this folder as FRAME_SENSOR_*.png");
    subcommand_->add_option("--color-supersample", color_supersample_,
                            "--color renders the output on an N×N finer grid and averages each pixel's sub-samples, "
                            "as a camera pixel integrates light and as the ground truth filters its texture over "
                            "the pixel's footprint (odd, 1 = one sample at the pixel centre)")
        ->capture_default_str()
        ->check(CLI::Range(1, 15))
        ->check(CLI::Validator(
            [](std::string& v) { return std::stoi(v) % 2 == 1 ? std::string() : "must be odd (a sub-sample on the pixel centre)"; },
            "ODD"));
  }

  Status Run(const GlobalOptions& /*global*/) override {
    HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<capture::SequenceReader> reader, capture::SequenceReader::Open(sequence_));
    if (!color_images_.empty() && !color_)
      return InvalidArgumentError("--color-images writes what --color scores: add --color");
    json out = {{"format", "holocap-eval"}, {"version", 1}, {"sequence", sequence_}};
    std::string table;
    if (!meshes_.empty()) {
      const fs::path manifest_path = fs::path(meshes_) / "manifest.json";
      HOLOCAP_ASSIGN_OR_RETURN(MeshManifest manifest, ReadMeshManifest(manifest_path.string()));
      if (manifest.frames.empty())
        return InvalidArgumentError(fmt::format("{}: frames: the list is empty; nothing to evaluate", manifest_path.string()));
      std::unique_ptr<capture::SequenceReader> heldout;
      if (color_) {
        const fs::path dir = fs::path(sequence_) / "groundtruth" / "heldout";
        if (!fs::exists(dir / "sequence.yaml"))
          return NotFoundError(fmt::format("--color: {} has no held-out views ({}); simulate the take with "
                                           "--heldout-views N", sequence_, dir.string()));
        HOLOCAP_ASSIGN_OR_RETURN(heldout, capture::SequenceReader::Open(dir.string()));
        if (!color_images_.empty()) {
          std::error_code ec;
          fs::create_directories(color_images_, ec);
          if (ec)
            return InvalidArgumentError(fmt::format("--color-images {}: cannot create the folder ({}); pick a "
                                                    "writable path", color_images_.string(), ec.message()));
        }
      }
      ColorScore color_total;
      std::set<int64_t> sequence_frames;
      for (const capture::FrameRow& row : reader->rows()) sequence_frames.insert(row.frame);

      json frames_json = json::array();
      SurfaceDistances pooled, pooled_curved, pooled_observed, pooled_unobserved, pooled_buried, pooled_all;
      struct {
        int frames = 0, separated = 0, bridged = 0, run = 0, longest_run = 0;
        std::vector<int64_t> bridged_frames;
        SurfaceDistances contact;
      } parts;
      // A fixed rig (no moving-sensor trajectory): completeness is also split by what it observes.
      const bool fixed_rig = !reader->HasGroundTruthTrajectory();
      table = fmt::format("{:>8} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10}\n", "frame", "acc mean", "acc rms",
                                      "acc med", "acc p95", "<=5mm", "<=10mm");
      table += fmt::format("{:>8} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10}\n", "", "mm", "mm", "mm", "mm", "compl",
                           "compl");
      for (size_t i = 0; i < manifest.frames.size(); ++i) {
        const MeshManifestFrame& entry = manifest.frames[i];
        if (!sequence_frames.contains(entry.frame))
          return InvalidArgumentError(fmt::format("{}: frames[{}].frame: {} is not a frame of {} (frames.csv has {} rows)",
                                                  manifest_path.string(), i, entry.frame, sequence_, reader->rows().size()));
        const fs::path mesh_path = fs::path(meshes_) / entry.file;
        Result<TriangleMesh> output = ReadOutputMesh(mesh_path);
        if (!output.ok())
          return output.status().WithContext(fmt::format("{}: frames[{}].file", manifest_path.string(), i));
        Result<TriangleMesh> gt = reader->ReadGroundTruthMesh(entry.frame);
        if (!gt.ok()) return gt.status().WithContext(fmt::format("ground truth of frame {}", entry.frame));
        Result<SurfaceDistances> computed =
            ComputeSurfaceDistances(*output, *gt, {.num_samples = samples_, .seed = seed_ + 2 * static_cast<uint64_t>(i)});
        if (!computed.ok())
          return computed.status().WithContext(fmt::format("frame {} ({} vs groundtruth)", entry.frame, mesh_path.string()));
        const SurfaceDistances all = std::move(*computed);
        const std::vector<bool> buried =
            SurfaceBuried(*gt, all.completeness_points, all.completeness_gt_triangle, kBuriedOffsetM);
        const SurfaceDistances outer = SplitCompleteness(all, buried, false);  // what completeness scores
        const SurfaceDistances inside = SplitCompleteness(all, buried, true);
        const SurfaceMetrics m = SummarizeSurfaceDistances(outer);
        json fj = MetricsJson(m);
        fj["completeness"]["buried"] = BuriedJson(outer, inside, all);
        pooled_buried.completeness_m.insert(pooled_buried.completeness_m.end(), inside.completeness_m.begin(),
                                            inside.completeness_m.end());
        pooled_all.completeness_m.insert(pooled_all.completeness_m.end(), all.completeness_m.begin(),
                                         all.completeness_m.end());
        // A GT of several parts (the simulator's contact take): their gap, whether one output component
        // bridges them once they have separated, and the contact region's accuracy and completeness.
        HOLOCAP_ASSIGN_OR_RETURN(PartSeparation sep, MeasurePartSeparation(*output, *gt, all.completeness_points,
                                                                           all.completeness_gt_triangle));
        if (sep.parts >= 2) {
          SurfaceDistances contact = SelectAccuracy(outer, sep.contact_triangles);
          for (size_t k = 0; k < outer.completeness_m.size(); ++k)
            if (sep.contact_triangles[outer.completeness_gt_triangle[k]])
              contact.completeness_m.push_back(outer.completeness_m[k]);
          fj["parts"] = {{"count", sep.parts},
                         {"gap_mm", 1000 * sep.gap_m},
                         {"separated", sep.separated},
                         {"bridged", sep.bridged},
                         {"bridge_vertices", sep.bridge_vertices},
                         {"contact_region", MetricsJson(SummarizeSurfaceDistances(contact))}};
          ++parts.frames;
          parts.separated += sep.separated;
          parts.bridged += sep.bridged;
          parts.run = sep.bridged ? parts.run + 1 : 0;
          parts.longest_run = std::max(parts.longest_run, parts.run);
          if (sep.bridged) parts.bridged_frames.push_back(entry.frame);
          parts.contact.accuracy_m.insert(parts.contact.accuracy_m.end(), contact.accuracy_m.begin(),
                                          contact.accuracy_m.end());
          parts.contact.completeness_m.insert(parts.contact.completeness_m.end(), contact.completeness_m.begin(),
                                              contact.completeness_m.end());
        }
        // The high-curvature region of this frame's GT surface.
        const std::vector<double> curvature = TriangleCurvature(*gt);
        const double threshold = Quantile(curvature, curvature_quantile_);
        std::vector<bool> curved(curvature.size());
        for (size_t t = 0; t < curvature.size(); ++t) curved[t] = curvature[t] >= threshold && curvature[t] > 0;
        const SurfaceDistances dc = SelectAccuracy(outer, curved);
        fj["high_curvature"] = MetricsJson(SummarizeSurfaceDistances(dc))["accuracy_mm"];
        pooled_curved.accuracy_m.insert(pooled_curved.accuracy_m.end(), dc.accuracy_m.begin(), dc.accuracy_m.end());
        if (fixed_rig) {
          Result<std::vector<uint8_t>> seen = capture::CountObservingCameras(
              reader->rig(), *gt, outer.completeness_points, outer.completeness_gt_triangle);
          if (!seen.ok()) return seen.status().WithContext(fmt::format("frame {}: observed surface", entry.frame));
          const SurfaceDistances o = SelectCompleteness(outer, *seen, true), u = SelectCompleteness(outer, *seen, false);
          fj["completeness"]["observed"] = ObservedJson(o, u);
          pooled_observed.completeness_m.insert(pooled_observed.completeness_m.end(), o.completeness_m.begin(),
                                                o.completeness_m.end());
          pooled_unobserved.completeness_m.insert(pooled_unobserved.completeness_m.end(), u.completeness_m.begin(),
                                                  u.completeness_m.end());
        }
        fj["frame"] = entry.frame;
        fj["file"] = entry.file;
        if (heldout)
          HOLOCAP_RETURN_IF_ERROR(ScoreColor(*heldout, entry.frame, *output, color_supersample_, color_images_, &color_total, &fj)
                                      .WithContext(fmt::format("--color, frame {}", entry.frame)));
        frames_json.push_back(std::move(fj));
        table += TableRow(std::to_string(entry.frame), m);
        pooled.accuracy_m.insert(pooled.accuracy_m.end(), outer.accuracy_m.begin(), outer.accuracy_m.end());
        pooled.completeness_m.insert(pooled.completeness_m.end(), outer.completeness_m.begin(), outer.completeness_m.end());
        spdlog::debug("eval: frame {}: accuracy mean {:.3f} mm", entry.frame, m.accuracy_mean_mm);
      }
      const SurfaceMetrics overall = SummarizeSurfaceDistances(pooled);
      table += TableRow("overall", overall);

      out["meshes"] = meshes_;
      out["samples_per_mesh"] = samples_;
      out["seed"] = seed_;
      out["frames"] = frames_json;
      json overall_json = MetricsJson(overall);
      overall_json["frames"] = manifest.frames.size();
      const SurfaceMetrics curved = SummarizeSurfaceDistances(pooled_curved);
      overall_json["high_curvature"] = MetricsJson(curved)["accuracy_mm"];
      overall_json["high_curvature"]["curvature_quantile"] = curvature_quantile_;
      table += fmt::format("p99.9 {:.3f} mm; high-curvature region (GT triangles >= the {:.2f} curvature quantile): "
                           "mean {:.3f}, median {:.3f}, p95 {:.3f} mm over {} samples\n",
                           overall.accuracy_p999_mm, curvature_quantile_, curved.accuracy_mean_mm,
                           curved.accuracy_median_mm, curved.accuracy_p95_mm, curved.accuracy_samples);
      overall_json["completeness"]["buried"] = BuriedJson(pooled, pooled_buried, pooled_all);
      if (parts.frames > 0) {
        const SurfaceMetrics c = SummarizeSurfaceDistances(parts.contact);
        overall_json["parts"] = {{"frames", parts.frames},
                                 {"separated_frames", parts.separated},
                                 {"bridged_frames", parts.bridged},
                                 {"longest_bridged_run", parts.longest_run},
                                 {"bridged", parts.bridged_frames},
                                 {"contact_region", MetricsJson(c)}};
        // The table line only for takes whose parts come apart (a skinned subject's touching
        // components, e.g. CesiumMan's, are never separated: the JSON still has them).
        if (parts.separated > 0)
          table += fmt::format("parts: {} frames with a GT of several parts, {} of them separated (gap > 10 mm); an output "
                               "component bridged them in {} (longest run {} frames); contact region (GT within 50 mm "
                               "of another part): accuracy mean {:.3f} mm, p95 {:.3f} mm, completeness {:.2f}% within 5 mm\n",
                               parts.frames, parts.separated, parts.bridged, parts.longest_run, c.accuracy_mean_mm,
                               c.accuracy_p95_mm, 100 * c.completeness_5mm);
      }
      {
        const SurfaceMetrics b = SummarizeSurfaceDistances(pooled_buried), a = SummarizeSurfaceDistances(pooled_all);
        const double total = static_cast<double>(pooled.completeness_m.size() + pooled_buried.completeness_m.size());
        table += fmt::format("completeness scores the GT's outer surface: {:.2f}% of the GT surface is buried inside "
                             "its own solid ({} mm out along it is still inside; {:.1f}% of that within 5 mm); "
                             "counting it too: {:.2f}% within 5 mm, {:.2f}% within 10 mm\n",
                             total > 0 ? 100 * pooled_buried.completeness_m.size() / total : 0.0,
                             1000 * kBuriedOffsetM, 100 * b.completeness_5mm, 100 * a.completeness_5mm,
                             100 * a.completeness_10mm);
      }
      if (fixed_rig) {
        overall_json["completeness"]["observed"] = ObservedJson(pooled_observed, pooled_unobserved);
        const SurfaceMetrics o = SummarizeSurfaceDistances(pooled_observed),
                             u = SummarizeSurfaceDistances(pooled_unobserved);
        const double total = static_cast<double>(o.completeness_samples + u.completeness_samples);
        table += fmt::format("completeness of the GT surface the rig observes ({:.1f}% of it: a depth camera sees it "
                             "within 75 deg incidence): {:.2f}% within 5 mm, {:.2f}% within 10 mm; of the unobserved "
                             "rest: {:.2f}% within 5 mm\n",
                             total > 0 ? 100 * o.completeness_samples / total : 0.0, 100 * o.completeness_5mm,
                             100 * o.completeness_10mm, 100 * u.completeness_5mm);
      }
      out["overall"] = overall_json;
      out["color"] = nullptr;
      if (heldout) {
        auto psnr = [](double se, int64_t n) { return n > 0 && se > 0 ? 10 * std::log10(255.0 * 255.0 * 3 * n / se) : 0.0; };
        const double pv = psnr(color_total.vertex_se, color_total.pixels);
        const double pt = psnr(color_total.texture_se, color_total.pixels);
        const double coverage = color_total.mask_pixels > 0 ? double(color_total.pixels) / color_total.mask_pixels : 0.0;
        out["color"] = {{"views", heldout->rig().sensors.size()},
                        {"images", color_total.views},
                        {"supersample", color_supersample_},
                        {"pixels", color_total.pixels},
                        {"coverage", coverage},
                        {"vertex_psnr_db", pv},
                        {"texture_psnr_db", color_total.textured ? json(pt) : json()},
                        {"gain_db", color_total.textured ? json(pt - pv) : json()},
                        {"interior",
                         {{"pixels", color_total.interior_pixels},
                          {"vertex_psnr_db", psnr(color_total.interior_vertex_se, color_total.interior_pixels)},
                          {"texture_psnr_db", color_total.textured ? json(psnr(color_total.interior_texture_se,
                                                                               color_total.interior_pixels))
                                                                   : json()}}}};
        if (color_total.textured)
          table += fmt::format("\ncolour on {} held-out views: atlas {:.2f} dB, vertex colour {:.2f} dB (gain {:+.2f} dB) "
                               "over {} px, {:.1f}% of the subject's pixels ({}×{} sub-samples per pixel)\n",
                               heldout->rig().sensors.size(), pt, pv, pt - pv, color_total.pixels, 100 * coverage,
                               color_supersample_, color_supersample_) +
                   fmt::format("  interior (3 px inside the silhouette): atlas {:.2f} dB, vertex colour {:.2f} dB over {} px\n",
                               psnr(color_total.interior_texture_se, color_total.interior_pixels),
                               psnr(color_total.interior_vertex_se, color_total.interior_pixels),
                               color_total.interior_pixels);
        else
          table += fmt::format("\ncolour on {} held-out views: vertex colour {:.2f} dB over {} px ({:.1f}% of the "
                               "subject); the meshes have no atlas (reconstruct --format obj)\n",
                               heldout->rig().sensors.size(), pv, color_total.pixels, 100 * coverage);
      }
    }
    out["trajectory"] = nullptr;

    if (!trajectory_.empty()) {
      if (!reader->HasGroundTruthTrajectory())
        return NotFoundError(fmt::format("--trajectory given, but {} has no groundtruth/trajectory.txt (only rigid, "
                                         "moving-sensor takes have one)", sequence_));
      HOLOCAP_ASSIGN_OR_RETURN(std::vector<TimedPose> gt, reader->ReadGroundTruthTrajectory());
      HOLOCAP_ASSIGN_OR_RETURN(std::vector<TimedPose> est, ReadTumTrajectory(trajectory_));
      Result<AteResult> ate = ComputeAte(gt, est);
      if (!ate.ok()) return ate.status().WithContext(fmt::format("--trajectory {}", trajectory_));
      Result<RpeResult> rpe = ComputeRpe(gt, est);
      if (!rpe.ok()) return rpe.status().WithContext(fmt::format("--trajectory {}", trajectory_));
      out["trajectory"] = {{"file", trajectory_},
                           {"pairs", ate->num_pairs},
                           {"ate_m", {{"rmse", ate->rmse_m}, {"mean", ate->mean_m}, {"median", ate->median_m},
                                      {"max", ate->max_m}}},
                           {"rpe", {{"pairs", rpe->num_pairs},
                                    {"translation_rmse_m", rpe->translation_rmse_m},
                                    {"translation_mean_m", rpe->translation_mean_m},
                                    {"rotation_rmse_deg", rpe->rotation_rmse_deg},
                                    {"rotation_mean_deg", rpe->rotation_mean_deg}}}};
      table += fmt::format("\ntrajectory: {} associated poses; ATE RMSE {:.2f} mm; RPE {:.2f} mm, {:.3f} deg per frame "
                           "(RMSE)\n", ate->num_pairs, 1e3 * ate->rmse_m, 1e3 * rpe->translation_rmse_m,
                           rpe->rotation_rmse_deg);
    }

    std::fputs(table.c_str(), stdout);
    std::fflush(stdout);
    if (!json_path_.empty()) HOLOCAP_RETURN_IF_ERROR(WriteTextAtomically(json_path_, out.dump(2) + "\n"));
    return OkStatus();
  }

 private:
  std::string sequence_;
  std::string meshes_;
  std::string json_path_;
  std::string trajectory_;
  int samples_ = 20000;
  int color_supersample_ = 5;
  std::filesystem::path color_images_;
  uint64_t seed_ = 1;
  double curvature_quantile_ = 0.9;
  bool color_ = false;
};

}  // namespace

std::unique_ptr<Command> AddEvalCommand(CLI::App& app) { return std::make_unique<EvalCommand>(app); }

}  // namespace holocap::server
