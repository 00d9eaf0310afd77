#include <fmt/format.h>

#include <set>

#include "calib/rig_io.h"
#include "capture/image_io.h"
#include "core/file_io.h"
#include "capture/sequence.h"
#include "core/ply_io.h"

namespace holocap::capture {
namespace {

namespace fs = std::filesystem;

Status MakeDirs(const fs::path& p) {
  std::error_code ec;
  fs::create_directories(p, ec);
  if (ec) return DataLossError(fmt::format("{}: cannot create the folder: {}", p.string(), ec.message()));
  return OkStatus();
}

void RemoveIfPresent(const fs::path& p) {
  std::error_code ec;
  fs::remove(p, ec);
}

}  // namespace

Result<std::unique_ptr<SequenceWriter>> SequenceWriter::Create(const fs::path& dir, const SequenceInfo& info,
                                                               const calib::Rig& rig,
                                                               const SequenceWriterOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(rig.Validate().WithContext(fmt::format("{}: cannot write the sequence", dir.string())));
  if (!(info.fps > 0)) return InvalidArgumentError(fmt::format("{}: fps must be positive, got {}", dir.string(), info.fps));
  if (info.units != "m" || info.up != "+y")
    return InvalidArgumentError(fmt::format("{}: only world units 'm' and up '+y' are supported", dir.string()));
  std::error_code ec;
  if (fs::exists(dir, ec)) {
    if (!fs::is_directory(dir, ec)) return InvalidArgumentError(fmt::format("{}: exists and is not a folder", dir.string()));
    if (!fs::is_empty(dir, ec) && !options.overwrite)
      return InvalidArgumentError(
          fmt::format("{}: the folder is not empty (choose a new folder, or allow overwriting)", dir.string()));
  }
  HOLOCAP_RETURN_IF_ERROR(MakeDirs(dir));
  for (const calib::Sensor& s : rig.sensors) {
    HOLOCAP_RETURN_IF_ERROR(MakeDirs(dir / s.id / "depth"));
    HOLOCAP_RETURN_IF_ERROR(MakeDirs(dir / s.id / "color"));
  }
  HOLOCAP_RETURN_IF_ERROR(calib::SaveRig(rig, (dir / "rig.yaml").string()));
  auto writer = std::make_unique<SequenceWriter>();
  writer->dir_ = dir;
  writer->info_ = info;
  writer->rig_ = rig;
  writer->options_ = options;
  return writer;
}

Status SequenceWriter::WriteFrameSet(const FrameSet& set) {
  if (finished_) return InternalError("SequenceWriter::WriteFrameSet after Finish()");
  if (set.index != static_cast<int64_t>(rows_.size()))
    return InvalidArgumentError(fmt::format("{}: frame sets must be written as 0, 1, 2, ... in order: expected frame "
                                            "{}, got {}",
                                            dir_.string(), rows_.size(), set.index));
  FrameRow row;
  row.frame = set.index;
  row.time_ns = set.rig_time_ns;
  row.sensor_stamp_ns.assign(rig_.sensors.size(), std::nullopt);
  const std::string stem = FrameStem(set.index);
  for (const Frame& f : set.frames) {
    if (f.sensor_index < 0 || f.sensor_index >= static_cast<int>(rig_.sensors.size()))
      return InvalidArgumentError(fmt::format("frame {}: sensor index {} is not in the rig ({} sensors)", set.index,
                                              f.sensor_index, rig_.sensors.size()));
    const calib::Sensor& s = rig_.sensors[f.sensor_index];
    if (row.sensor_stamp_ns[f.sensor_index])
      return InvalidArgumentError(fmt::format("frame {}: sensor '{}' appears twice in the frame set", set.index, s.id));
    if (f.depth.width() != s.depth.width || f.depth.height() != s.depth.height)
      return InvalidArgumentError(fmt::format("frame {} sensor '{}': depth is {}x{}, the rig says {}x{}", set.index,
                                              s.id, f.depth.width(), f.depth.height(), s.depth.width, s.depth.height));
    if (f.depth.unit_m != s.depth_unit_m)
      return InvalidArgumentError(fmt::format("frame {} sensor '{}': depth unit_m is {}, the rig says {} (convert the "
                                              "counts first)",
                                              set.index, s.id, f.depth.unit_m, s.depth_unit_m));
    if (!f.color.empty() && (f.color.width() != s.color.width || f.color.height() != s.color.height))
      return InvalidArgumentError(fmt::format("frame {} sensor '{}': colour is {}x{}, the rig says {}x{}", set.index,
                                              s.id, f.color.width(), f.color.height(), s.color.width, s.color.height));
    if (!f.mask.empty() && (f.mask.width() != s.depth.width || f.mask.height() != s.depth.height))
      return InvalidArgumentError(fmt::format("frame {} sensor '{}': mask is {}x{}, the depth size is {}x{}", set.index,
                                              s.id, f.mask.width(), f.mask.height(), s.depth.width, s.depth.height));
    row.sensor_stamp_ns[f.sensor_index] = f.stamp_ns;
    const fs::path base = dir_ / s.id;
    HOLOCAP_RETURN_IF_ERROR(WriteDepthPng(f.depth, base / "depth" / (stem + ".png")));
    if (!f.color.empty()) {
      const fs::path color = base / "color" / (stem + (options_.color_jpeg ? ".jpg" : ".png"));
      HOLOCAP_RETURN_IF_ERROR(WriteColorImage(f.color, color, 95));
      // An overwritten sequence may hold the other extension from before; the reader prefers .png.
      RemoveIfPresent(base / "color" / (stem + (options_.color_jpeg ? ".png" : ".jpg")));
    }
    if (!f.mask.empty()) {
      HOLOCAP_RETURN_IF_ERROR(MakeDirs(base / "mask"));
      HOLOCAP_RETURN_IF_ERROR(WriteMaskPng(f.mask, base / "mask" / (stem + ".png")));
    }
  }
  if (options_.overwrite) {
    // Files left by an earlier sequence in this folder would contradict frames.csv.
    for (size_t i = 0; i < rig_.sensors.size(); ++i) {
      const fs::path base = dir_ / rig_.sensors[i].id;
      bool has_color = false, has_mask = false;
      for (const Frame& f : set.frames)
        if (f.sensor_index == static_cast<int>(i)) has_color = !f.color.empty(), has_mask = !f.mask.empty();
      if (!row.sensor_stamp_ns[i]) RemoveIfPresent(base / "depth" / (stem + ".png"));
      if (!has_color) {
        RemoveIfPresent(base / "color" / (stem + ".png"));
        RemoveIfPresent(base / "color" / (stem + ".jpg"));
      }
      if (!has_mask) RemoveIfPresent(base / "mask" / (stem + ".png"));
    }
  }
  rows_.push_back(std::move(row));
  return OkStatus();
}

Status SequenceWriter::CopyColorFile(int sensor_index, int64_t frame, const fs::path& source) {
  if (sensor_index < 0 || sensor_index >= static_cast<int>(rig_.sensors.size()))
    return InvalidArgumentError(fmt::format("sensor index {} is not in the rig", sensor_index));
  if (frame < 0 || frame >= static_cast<int64_t>(rows_.size()) || !rows_[frame].sensor_stamp_ns[sensor_index])
    return InvalidArgumentError(
        fmt::format("CopyColorFile: frame {} of sensor {} has not been written yet", frame, sensor_index));
  std::string ext = source.extension().string();
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (ext == ".jpeg") ext = ".jpg";
  if (ext != ".png" && ext != ".jpg")
    return InvalidArgumentError(fmt::format("{}: colour must be .png or .jpg", source.string()));
  const calib::Sensor& s = rig_.sensors[sensor_index];
  HOLOCAP_ASSIGN_OR_RETURN(ImageShape shape, ProbeImage(source));
  if (shape.channels != 3 || shape.depth_bits != 8)
    return InvalidArgumentError(fmt::format("{}: expected an 8-bit 3-channel colour image, got {}-bit {}-channel",
                                            source.string(), shape.depth_bits, shape.channels));
  if (shape.width != s.color.width || shape.height != s.color.height)
    return InvalidArgumentError(fmt::format("{}: image is {}x{}, but the rig's colour size of sensor '{}' is {}x{}",
                                            source.string(), shape.width, shape.height, s.id, s.color.width,
                                            s.color.height));
  std::error_code ec;
  const fs::path target = dir_ / s.id / "color" / (FrameStem(frame) + ext);
  const fs::path tmp = target.string() + ".tmp-copy";
  fs::copy_file(source, tmp, fs::copy_options::overwrite_existing, ec);
  if (ec) {
    RemoveIfPresent(tmp);
    return DataLossError(fmt::format("{}: cannot copy from {}: {}", target.string(), source.string(), ec.message()));
  }
  fs::rename(tmp, target, ec);
  if (ec) {
    RemoveIfPresent(tmp);
    return DataLossError(fmt::format("{}: cannot move the copy into place: {}", target.string(), ec.message()));
  }
  RemoveIfPresent(dir_ / s.id / "color" / (FrameStem(frame) + (ext == ".png" ? ".jpg" : ".png")));
  return OkStatus();
}

Status SequenceWriter::WriteGroundTruthMesh(int64_t frame, const TriangleMesh& mesh) {
  HOLOCAP_RETURN_IF_ERROR(MakeDirs(dir_ / "groundtruth" / "mesh"));
  return WritePly(mesh, (dir_ / "groundtruth" / "mesh" / (FrameStem(frame) + ".ply")).string());
}

Status SequenceWriter::WriteGroundTruthTrajectory(const std::vector<TimedPose>& poses) {
  HOLOCAP_RETURN_IF_ERROR(MakeDirs(dir_ / "groundtruth"));
  return WriteTumTrajectory(poses, (dir_ / "groundtruth" / "trajectory.txt").string());
}

Status SequenceWriter::Finish() {
  if (finished_) return InternalError("SequenceWriter::Finish called twice");
  std::string csv = "frame,time_ns";
  for (const calib::Sensor& s : rig_.sensors) csv += "," + s.id;
  csv += "\n";
  for (const FrameRow& r : rows_) {
    csv += fmt::format("{},{}", r.frame, r.time_ns);
    for (const auto& stamp : r.sensor_stamp_ns) csv += stamp ? fmt::format(",{}", *stamp) : std::string(",");
    csv += "\n";
  }
  HOLOCAP_RETURN_IF_ERROR(WriteFileAtomically((dir_ / "frames.csv").string(), csv));
  std::string name = info_.name;
  std::string quoted = "\"";
  for (char c : name) {
    if (c == '"' || c == '\\') quoted += '\\';
    if (static_cast<unsigned char>(c) < 0x20) continue;  // no control characters in a name
    quoted += c;
  }
  quoted += "\"";
  const std::string yaml = fmt::format(
      "format: holocap-sequence\nversion: 1\nname: {}\nfps: {}\nframe_count: {}\nworld: {{units: m, up: +y}}\n",
      quoted, info_.fps, rows_.size());
  HOLOCAP_RETURN_IF_ERROR(WriteFileAtomically((dir_ / "sequence.yaml").string(), yaml));
  finished_ = true;
  return OkStatus();
}

}  // namespace holocap::capture
