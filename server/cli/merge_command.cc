// `holocap merge --out DIR PART [PART ...]`: joins reconstruction output folders made from
// disjoint frame ranges of one take (a farm: `holocap reconstruct --frames A:B --out PART` on each
// machine) into one folder that `holocap eval`, `holocap export` and players read as one take.
//
// Each PART's manifest.json lists its frames; the mesh files (mesh/NNNNNN.<ext>, and for OBJ the
// .mtl and .png beside it) are hard-linked into DIR (copied when DIR is on another file system),
// each under its own name first and then renamed, and DIR/manifest.json is written last, so an
// interrupted merge never leaves a manifest that lists a missing mesh. When every part has a
// report.json (reconstruct writes one), DIR/report.json holds all their frames, ordered by frame,
// with the counts summed, the largest peak RSS and `parts` listing the folders. Refused, naming
// the file and field: a part without a readable manifest, parts with different fps, a frame in
// two parts, parts reconstructed from different sequences, a DIR that is one of the parts.
#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <set>

#include "core/file_io.h"
#include "core/mesh_manifest.h"
#include "server/cli/command.h"

namespace holocap::server {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

// `file` and, for an OBJ, the files beside it that share its stem (NNNNNN.mtl, NNNNNN.png).
std::vector<fs::path> FilesOfFrame(const fs::path& part, const std::string& file) {
  std::vector<fs::path> out{file};
  const fs::path p(file);
  if (p.extension() != ".obj") return out;
  for (const char* ext : {".mtl", ".png"}) {
    fs::path sibling = p;
    sibling.replace_extension(ext);
    if (fs::exists(part / sibling)) out.push_back(sibling);
  }
  return out;
}

// Hard link (or copy) src to dst through dst.tmp, then rename over dst.
Status PlaceFile(const fs::path& src, const fs::path& dst) {
  std::error_code ec;
  fs::create_directories(dst.parent_path(), ec);
  if (ec) return DataLossError(fmt::format("{}: cannot create the folder: {}", dst.parent_path().string(), ec.message()));
  const fs::path tmp = dst.string() + ".tmp";
  fs::remove(tmp, ec);
  fs::create_hard_link(src, tmp, ec);
  if (ec) {
    ec.clear();
    fs::copy_file(src, tmp, fs::copy_options::overwrite_existing, ec);
    if (ec) {
      fs::remove(tmp, ec);
      return DataLossError(fmt::format("{} -> {}: cannot copy: {}", src.string(), tmp.string(), ec.message()));
    }
  }
  fs::rename(tmp, dst, ec);
  if (ec) {
    std::error_code ignored;
    fs::remove(tmp, ignored);
    return DataLossError(fmt::format("{} -> {}: cannot rename: {}", tmp.string(), dst.string(), ec.message()));
  }
  return OkStatus();
}

// The per-frame counts of a reconstruct report, summed over the parts.
constexpr const char* kCountKeys[] = {"frames_processed", "frames_ok",     "frames_degraded", "frames_lost",
                                      "frames_reinit",    "frames_skipped", "key_frames"};

Result<json> ReadReport(const fs::path& path) {
  HOLOCAP_ASSIGN_OR_RETURN(const std::string text, ReadFileToString(path.string()));
  json j;
  try {
    j = json::parse(text);
  } catch (const json::parse_error& e) {
    const int line = LineOfOffset(text, e.byte > 0 ? e.byte - 1 : 0);  // e.byte is 1-based
    return InvalidArgumentError(fmt::format("{}:{}: malformed JSON ({}); re-run holocap reconstruct for this part",
                                            path.string(), line, e.what()));
  }
  if (!j.is_object() || j.value("format", std::string()) != "holocap-reconstruct-report")
    return InvalidArgumentError(fmt::format("{}: format: expected \"holocap-reconstruct-report\"", path.string()));
  if (!j.contains("frames") || !j["frames"].is_array())
    return InvalidArgumentError(fmt::format("{}: frames: expected an array", path.string()));
  for (const char* key : kCountKeys)
    if (j.contains(key) && !j[key].is_number_integer())
      return InvalidArgumentError(fmt::format("{}: {}: expected an integer, found {}", path.string(), key, j[key].dump()));
  if (j.contains("sequence") && !j["sequence"].is_string())
    return InvalidArgumentError(fmt::format("{}: sequence: expected a string", path.string()));
  if (j.contains("peak_rss_mb") && !j["peak_rss_mb"].is_number())
    return InvalidArgumentError(fmt::format("{}: peak_rss_mb: expected a number", path.string()));
  for (size_t i = 0; i < j["frames"].size(); ++i)
    if (!j["frames"][i].is_object() || !j["frames"][i].contains("frame") || !j["frames"][i]["frame"].is_number_integer())
      return InvalidArgumentError(fmt::format("{}: frames[{}].frame: expected an integer", path.string(), i));
  return j;
}

class MergeCommand final : public Command {
 public:
  explicit MergeCommand(CLI::App& app)
      : Command(app.add_subcommand("merge", "Join reconstruction output folders of disjoint frame ranges of one take "
                                            "(e.g. from a farm) into one folder")) {
    subcommand_->add_option("--out", out_, "Folder to write (mesh/, manifest.json, report.json)")->required();
    subcommand_->add_option("parts", parts_, "Reconstruction output folders, each with manifest.json")
        ->required()
        ->expected(1, -1);
  }

  Status Run(const GlobalOptions&) override {
    const fs::path out(out_);
    std::error_code ec;
    for (const std::string& p : parts_)
      if (fs::exists(out, ec) && fs::equivalent(fs::path(p), out, ec))
        return InvalidArgumentError(fmt::format("--out {}: is one of the parts ({}); merge into a new folder", out_, p));

    struct Entry {
      size_t part;
      MeshManifestFrame frame;
    };
    std::map<int64_t, Entry> frames;  // by frame number
    double fps = 0;
    for (size_t k = 0; k < parts_.size(); ++k) {
      const fs::path manifest_path = fs::path(parts_[k]) / "manifest.json";
      Result<MeshManifest> m = ReadMeshManifest(manifest_path.string());
      if (!m.ok())
        return m.status().WithContext(fmt::format("part {} (a holocap reconstruct output folder?)", parts_[k]));
      if (k == 0) fps = m->fps;
      if (m->fps != fps)
        return InvalidArgumentError(fmt::format("{}: fps: {} but {} has {}; parts of one take share its fps",
                                                manifest_path.string(), m->fps, parts_[0], fps));
      for (size_t i = 0; i < m->frames.size(); ++i) {
        const MeshManifestFrame& f = m->frames[i];
        const auto [it, inserted] = frames.emplace(f.frame, Entry{k, f});
        if (!inserted)
          return InvalidArgumentError(fmt::format(
              "{}: frames[{}].frame: {} is also in {}/manifest.json; reconstruct the parts with disjoint --frames ranges",
              manifest_path.string(), i, f.frame, parts_[it->second.part]));
        if (!fs::exists(fs::path(parts_[k]) / f.file))
          return NotFoundError(fmt::format("{}: frames[{}].file: {} does not exist", manifest_path.string(), i,
                                           (fs::path(parts_[k]) / f.file).string()));
      }
    }

    // Reports: merged when every part has one.
    std::vector<json> reports;
    fs::path first_report;
    for (const std::string& p : parts_) {
      const fs::path rp = fs::path(p) / "report.json";
      if (!fs::exists(rp)) continue;
      HOLOCAP_ASSIGN_OR_RETURN(json r, ReadReport(rp));
      const std::string sequence = r.value("sequence", std::string());
      if (reports.empty()) first_report = rp;
      else if (sequence != reports[0].value("sequence", std::string()))
        return InvalidArgumentError(fmt::format("{}: sequence: {} but {} has {}; merge parts of one take", rp.string(),
                                                sequence, first_report.string(),
                                                reports[0].value("sequence", std::string())));
      reports.push_back(std::move(r));
    }
    if (!reports.empty() && reports.size() != parts_.size())
      spdlog::warn("merge: {} of {} parts have a report.json; writing no merged report", reports.size(), parts_.size());

    // Mesh files, then the manifest, then the report.
    std::set<fs::path> placed;
    MeshManifest merged;
    merged.fps = fps;
    for (const auto& [frame, e] : frames) {
      for (const fs::path& rel : FilesOfFrame(parts_[e.part], e.frame.file)) {
        if (!placed.insert(rel.lexically_normal()).second)
          return InvalidArgumentError(fmt::format("{}/manifest.json: frame {}: file {} is also claimed by another "
                                                  "frame", parts_[e.part], frame, rel.string()));
        HOLOCAP_RETURN_IF_ERROR(PlaceFile(fs::path(parts_[e.part]) / rel, out / rel));
      }
      merged.frames.push_back(e.frame);
    }
    HOLOCAP_RETURN_IF_ERROR(WriteMeshManifest(merged, (out / "manifest.json").string()));
    if (reports.empty() || reports.size() != parts_.size()) {
      fs::remove(out / "report.json", ec);  // a stale one from an earlier merge into DIR would mislead
    } else {
      json r = reports[0];
      json all = json::array();
      for (const char* key : kCountKeys) r[key] = 0;
      double peak = 0;
      for (const json& p : reports) {
        for (const char* key : kCountKeys) r[key] = r[key].get<int64_t>() + p.value(key, int64_t{0});
        peak = std::max(peak, p.value("peak_rss_mb", 0.0));
        for (const json& f : p["frames"]) all.push_back(f);
      }
      std::stable_sort(all.begin(), all.end(),
                       [](const json& a, const json& b) { return a["frame"].get<int64_t>() < b["frame"].get<int64_t>(); });
      r["peak_rss_mb"] = peak;
      r["frames"] = std::move(all);
      json parts = json::array();
      for (const std::string& p : parts_) parts.push_back(fs::absolute(p).lexically_normal().string());
      r["parts"] = std::move(parts);
      HOLOCAP_RETURN_IF_ERROR(WriteFileAtomically((out / "report.json").string(), r.dump(1)));
    }
    std::printf("merge: %zu frames from %zu parts -> %s/{manifest.json,%smesh/}\n", merged.frames.size(), parts_.size(),
                out_.c_str(), reports.size() == parts_.size() ? "report.json," : "");
    return OkStatus();
  }

 private:
  std::string out_;
  std::vector<std::string> parts_;
};

}  // namespace

std::unique_ptr<Command> AddMergeCommand(CLI::App& app) { return std::make_unique<MergeCommand>(app); }

}  // namespace holocap::server
