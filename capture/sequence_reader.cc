#include <fmt/format.h>

#include <charconv>
#include <cmath>
#include <fstream>
#include <set>
#include <sstream>

#include "calib/rig_io.h"
#include "capture/image_io.h"
#include "capture/sequence.h"
#include "core/config.h"
#include "core/ply_io.h"

namespace holocap::capture {
namespace {

namespace fs = std::filesystem;

Result<std::string> ReadText(const fs::path& path) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) return NotFoundError(fmt::format("{}: no such file", path.string()));
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFoundError(fmt::format("{}: cannot open the file (check permissions)", path.string()));
  std::stringstream ss;
  ss << in.rdbuf();
  if (in.bad()) return DataLossError(fmt::format("{}: read error", path.string()));
  return ss.str();
}

// Lines without their '\n' (and a trailing '\r' from CRLF files).
std::vector<std::string> SplitLines(const std::string& text) {
  std::vector<std::string> lines;
  size_t start = 0;
  while (start < text.size()) {
    size_t end = text.find('\n', start);
    if (end == std::string::npos) end = text.size();
    std::string line = text.substr(start, end - start);
    if (!line.empty() && line.back() == '\r') line.pop_back();
    lines.push_back(std::move(line));
    start = end + 1;
  }
  return lines;
}

std::vector<std::string> SplitCells(const std::string& line) {
  std::vector<std::string> cells;
  size_t start = 0;
  while (true) {
    const size_t comma = line.find(',', start);
    std::string cell = line.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
    // Cells are numbers or ids; surrounding spaces carry no meaning.
    const size_t b = cell.find_first_not_of(" \t");
    const size_t e = cell.find_last_not_of(" \t");
    cells.push_back(b == std::string::npos ? std::string() : cell.substr(b, e - b + 1));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return cells;
}

bool ParseInt64(const std::string& s, int64_t* out) {
  if (s.empty()) return false;
  const char* end = s.data() + s.size();
  auto [p, ec] = std::from_chars(s.data(), end, *out);
  return ec == std::errc() && p == end;
}

std::string Join(const std::vector<std::string>& v) {
  std::string out;
  for (const std::string& s : v) out += (out.empty() ? "" : ", ") + s;
  return out;
}

Result<SequenceInfo> ParseSequenceYaml(const fs::path& path) {
  HOLOCAP_ASSIGN_OR_RETURN(Config config, Config::Load(path.string()));
  const ConfigNode root = config.root();
  if (!root.IsMap()) return root.Error("expected a map (format: holocap-sequence, version: 1, ...)");
  HOLOCAP_RETURN_IF_ERROR(root.CheckKnownKeys({"format", "version", "name", "fps", "frame_count", "world"}));
  HOLOCAP_ASSIGN_OR_RETURN(std::string format, root.Get<std::string>("format"));
  if (format != "holocap-sequence") {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode n, root.Child("format"));
    return n.Error(fmt::format("expected 'holocap-sequence', got '{}'", format));
  }
  HOLOCAP_ASSIGN_OR_RETURN(int version, root.Get<int>("version"));
  if (version != 1) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode n, root.Child("version"));
    return n.Error(fmt::format("version {} is not supported (this holocap reads version 1)", version));
  }
  SequenceInfo info;
  HOLOCAP_ASSIGN_OR_RETURN(info.name, root.Get<std::string>("name"));
  HOLOCAP_ASSIGN_OR_RETURN(info.fps, root.Get<double>("fps"));
  if (!(info.fps > 0)) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode n, root.Child("fps"));
    return n.Error(fmt::format("must be positive, got {}", info.fps));
  }
  HOLOCAP_ASSIGN_OR_RETURN(info.frame_count, root.Get<int64_t>("frame_count"));
  if (info.frame_count < 0) {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode n, root.Child("frame_count"));
    return n.Error(fmt::format("must be non-negative, got {}", info.frame_count));
  }
  HOLOCAP_ASSIGN_OR_RETURN(ConfigNode world, root.Child("world"));
  HOLOCAP_RETURN_IF_ERROR(world.CheckKnownKeys({"units", "up"}));
  HOLOCAP_ASSIGN_OR_RETURN(info.units, world.Get<std::string>("units"));
  HOLOCAP_ASSIGN_OR_RETURN(info.up, world.Get<std::string>("up"));
  if (info.units != "m") {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode n, world.Child("units"));
    return n.Error(fmt::format("only 'm' (metres) is supported, got '{}'", info.units));
  }
  if (info.up != "+y") {
    HOLOCAP_ASSIGN_OR_RETURN(ConfigNode n, world.Child("up"));
    return n.Error(fmt::format("only '+y' is supported, got '{}' (rotate the rig's world_T_depth instead)", info.up));
  }
  return info;
}

Result<std::vector<FrameRow>> ParseFramesCsv(const fs::path& path, const calib::Rig& rig) {
  HOLOCAP_ASSIGN_OR_RETURN(std::string text, ReadText(path));
  const std::vector<std::string> lines = SplitLines(text);
  const std::string file = path.string();
  if (lines.empty() || lines[0].empty())
    return InvalidArgumentError(fmt::format("{}:1: missing header (expected frame,time_ns,<sensor-id>,...)", file));
  const std::vector<std::string> header = SplitCells(lines[0]);
  if (header.size() < 2 || header[0] != "frame" || header[1] != "time_ns")
    return InvalidArgumentError(
        fmt::format("{}:1: the header must start with 'frame,time_ns', got '{}'", file, lines[0]));
  std::vector<std::string> ids;
  for (const calib::Sensor& s : rig.sensors) ids.push_back(s.id);
  std::vector<int> column_sensor;  // header column (from 2) → rig sensor index
  std::set<std::string> seen;
  for (size_t c = 2; c < header.size(); ++c) {
    const int index = rig.IndexOf(header[c]);
    if (index < 0)
      return InvalidArgumentError(fmt::format("{}:1: column '{}' is not a sensor of rig.yaml (its sensors: {})", file,
                                              header[c], Join(ids)));
    if (!seen.insert(header[c]).second)
      return InvalidArgumentError(fmt::format("{}:1: column '{}' appears twice", file, header[c]));
    column_sensor.push_back(index);
  }
  for (const std::string& id : ids)
    if (!seen.count(id))
      return InvalidArgumentError(fmt::format(
          "{}:1: sensor '{}' of rig.yaml has no column (the header must list every sensor: frame,time_ns,{})", file, id,
          fmt::join(ids, ",")));

  std::vector<FrameRow> rows;
  for (size_t l = 1; l < lines.size(); ++l) {
    const size_t line_no = l + 1;
    if (lines[l].empty()) {
      bool rest_empty = true;
      for (size_t k = l; k < lines.size(); ++k) rest_empty &= lines[k].empty();
      if (rest_empty) break;
      return InvalidArgumentError(fmt::format("{}:{}: empty line inside the table (remove it)", file, line_no));
    }
    const std::vector<std::string> cells = SplitCells(lines[l]);
    if (cells.size() != header.size())
      return InvalidArgumentError(fmt::format("{}:{}: expected {} cells ({}), got {}", file, line_no, header.size(),
                                              lines[0], cells.size()));
    FrameRow row;
    if (!ParseInt64(cells[0], &row.frame))
      return InvalidArgumentError(
          fmt::format("{}:{}: column 'frame': expected an integer frame number, got '{}'", file, line_no, cells[0]));
    if (row.frame != static_cast<int64_t>(rows.size()))
      return InvalidArgumentError(fmt::format(
          "{}:{}: column 'frame': expected frame {} (rows are numbered 0, 1, 2, ... in order), got {}", file, line_no,
          rows.size(), row.frame));
    if (!ParseInt64(cells[1], &row.time_ns))
      return InvalidArgumentError(fmt::format(
          "{}:{}: column 'time_ns': expected an integer timestamp in ns, got '{}'", file, line_no, cells[1]));
    row.sensor_stamp_ns.assign(rig.sensors.size(), std::nullopt);
    for (size_t c = 2; c < cells.size(); ++c) {
      if (cells[c].empty()) continue;  // dropped
      int64_t stamp = 0;
      if (!ParseInt64(cells[c], &stamp))
        return InvalidArgumentError(
            fmt::format("{}:{}: column '{}': expected an integer timestamp in ns (or an empty cell for a dropped "
                        "frame), got '{}'",
                        file, line_no, header[c], cells[c]));
      row.sensor_stamp_ns[column_sensor[c - 2]] = stamp;
    }
    rows.push_back(std::move(row));
  }
  return rows;
}

Status CheckSize(const fs::path& path, int width, int height, const calib::Sensor& sensor, std::string_view what,
                 const CameraModel& expected) {
  if (width == expected.width && height == expected.height) return OkStatus();
  return InvalidArgumentError(fmt::format("{}: image is {}x{}, but rig.yaml gives sensor '{}' {} size {}x{} (fix "
                                          "rig.yaml's {}.size or the image)",
                                          path.string(), width, height, sensor.id, what, expected.width,
                                          expected.height, what));
}

// One sensor's frame: depth (required), colour and mask (when their files exist).
Result<Frame> ReadFrame(const SequenceReader& reader, int sensor_index, const FrameRow& row) {
  const calib::Sensor& sensor = reader.rig().sensors[sensor_index];
  Frame frame;
  frame.sensor_index = sensor_index;
  frame.stamp_ns = *row.sensor_stamp_ns[sensor_index];
  const fs::path depth_path = reader.DepthPath(sensor_index, row.frame);
  HOLOCAP_ASSIGN_OR_RETURN(frame.depth, ReadDepthPng(depth_path, sensor.depth_unit_m));
  HOLOCAP_RETURN_IF_ERROR(CheckSize(depth_path, frame.depth.width(), frame.depth.height(), sensor, "depth", sensor.depth));
  std::error_code ec;
  const fs::path color_path = reader.ColorPath(sensor_index, row.frame);
  if (fs::exists(color_path, ec)) {
    HOLOCAP_ASSIGN_OR_RETURN(frame.color, ReadColorImage(color_path));
    HOLOCAP_RETURN_IF_ERROR(
        CheckSize(color_path, frame.color.width(), frame.color.height(), sensor, "color", sensor.color));
  }
  const fs::path mask_path = reader.MaskPath(sensor_index, row.frame);
  if (fs::exists(mask_path, ec)) {
    HOLOCAP_ASSIGN_OR_RETURN(frame.mask, ReadMaskPng(mask_path));
    HOLOCAP_RETURN_IF_ERROR(
        CheckSize(mask_path, frame.mask.width(), frame.mask.height(), sensor, "depth (masks use the depth size)",
                  sensor.depth));
  }
  return frame;
}

}  // namespace

std::string FrameStem(int64_t frame) { return fmt::format("{:06d}", frame); }


Result<std::unique_ptr<SequenceReader>> SequenceReader::Open(const fs::path& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec))
    return NotFoundError(fmt::format("{}: no such sequence folder (expected sequence.yaml, rig.yaml, frames.csv in it)",
                                     dir.string()));
  auto reader = std::make_unique<SequenceReader>();
  reader->dir_ = dir;
  HOLOCAP_ASSIGN_OR_RETURN(reader->info_, ParseSequenceYaml(dir / "sequence.yaml"));
  HOLOCAP_ASSIGN_OR_RETURN(reader->rig_, calib::LoadRig((dir / "rig.yaml").string()));
  HOLOCAP_ASSIGN_OR_RETURN(reader->rows_, ParseFramesCsv(dir / "frames.csv", reader->rig_));
  if (static_cast<int64_t>(reader->rows_.size()) != reader->info_.frame_count)
    return InvalidArgumentError(fmt::format("{}: frame_count is {}, but {} has {} rows (make them agree)",
                                            (dir / "sequence.yaml").string(), reader->info_.frame_count,
                                            (dir / "frames.csv").string(), reader->rows_.size()));
  for (size_t i = 0; i < reader->rig_.sensors.size(); ++i) {
    const fs::path folder = dir / reader->rig_.sensors[i].id;
    if (!fs::is_directory(folder, ec))
      return NotFoundError(fmt::format("{}: the folder of sensor '{}' (listed in rig.yaml) does not exist",
                                       folder.string(), reader->rig_.sensors[i].id));
    bool any_present = false;
    for (const FrameRow& row : reader->rows_) any_present |= row.sensor_stamp_ns[i].has_value();
    if (any_present && !fs::is_directory(folder / "depth", ec))
      return NotFoundError(fmt::format("{}: the depth folder of sensor '{}' does not exist, but frames.csv lists "
                                       "frames for it",
                                       (folder / "depth").string(), reader->rig_.sensors[i].id));
  }
  return reader;
}

fs::path SequenceReader::DepthPath(int sensor_index, int64_t frame) const {
  return dir_ / rig_.sensors[sensor_index].id / "depth" / (FrameStem(frame) + ".png");
}

fs::path SequenceReader::ColorPath(int sensor_index, int64_t frame) const {
  const fs::path base = dir_ / rig_.sensors[sensor_index].id / "color";
  fs::path png = base / (FrameStem(frame) + ".png");
  std::error_code ec;
  if (fs::exists(png, ec)) return png;
  fs::path jpg = base / (FrameStem(frame) + ".jpg");
  if (fs::exists(jpg, ec)) return jpg;
  return png;
}

fs::path SequenceReader::MaskPath(int sensor_index, int64_t frame) const {
  return dir_ / rig_.sensors[sensor_index].id / "mask" / (FrameStem(frame) + ".png");
}

Result<FrameSet> SequenceReader::ReadFrameSet(int64_t frame) const {
  if (frame < 0 || frame >= static_cast<int64_t>(rows_.size()))
    return NotFoundError(fmt::format("{}: frame {} is out of range (the sequence has {} frames)", dir_.string(), frame,
                                     rows_.size()));
  const FrameRow& row = rows_[frame];
  FrameSet set;
  set.index = row.frame;
  set.rig_time_ns = row.time_ns;
  for (size_t i = 0; i < rig_.sensors.size(); ++i) {
    if (!row.sensor_stamp_ns[i]) continue;  // dropped: frames.csv says so
    HOLOCAP_ASSIGN_OR_RETURN(Frame f, ReadFrame(*this, static_cast<int>(i), row));
    set.frames.push_back(std::move(f));
  }
  return set;
}

bool SequenceReader::HasGroundTruthMeshes() const {
  std::error_code ec;
  return fs::exists(dir_ / "groundtruth" / "mesh" / (FrameStem(0) + ".ply"), ec);
}

Result<TriangleMesh> SequenceReader::ReadGroundTruthMesh(int64_t frame) const {
  return ReadPly((dir_ / "groundtruth" / "mesh" / (FrameStem(frame) + ".ply")).string());
}

bool SequenceReader::HasGroundTruthTrajectory() const {
  std::error_code ec;
  return fs::exists(dir_ / "groundtruth" / "trajectory.txt", ec);
}

Result<std::vector<TimedPose>> SequenceReader::ReadGroundTruthTrajectory() const {
  return ::holocap::ReadTumTrajectory((dir_ / "groundtruth" / "trajectory.txt").string());
}

SequenceReader::CheckReport SequenceReader::Check(const CheckOptions& options) const {
  CheckReport report;
  auto problem = [&](std::string text) {
    if (report.problems.size() < options.max_problems) report.problems.push_back(std::move(text));
  };
  std::error_code ec;
  bool decoded_first = false;
  for (const FrameRow& row : rows_) {
    bool decode_row = options.deep;
    for (size_t i = 0; i < rig_.sensors.size(); ++i) {
      ++report.cells;
      const int s = static_cast<int>(i);
      const fs::path depth = DepthPath(s, row.frame);
      const fs::path color = ColorPath(s, row.frame);
      const fs::path mask = MaskPath(s, row.frame);
      const bool has_depth = fs::exists(depth, ec), has_color = fs::exists(color, ec), has_mask = fs::exists(mask, ec);
      report.depth_images += has_depth;
      report.color_images += has_color;
      report.mask_images += has_mask;
      if (!row.sensor_stamp_ns[i]) {
        ++report.dropped_cells;
        for (const fs::path* p : {&depth, &color, &mask}) {
          if (fs::exists(*p, ec)) {
            ++report.stray_images;
            problem(fmt::format("{}: present, but frames.csv marks frame {} of sensor '{}' as dropped (empty cell)",
                                p->string(), row.frame, rig_.sensors[i].id));
          }
        }
        continue;
      }
      if (!has_depth) {
        ++report.missing_images;
        problem(fmt::format("{}: missing (frames.csv lists frame {} of sensor '{}'; leave its cell empty if it was "
                            "dropped)",
                            depth.string(), row.frame, rig_.sensors[i].id));
        continue;
      }
      if (!decoded_first) decode_row = true;
    }
    if (!decode_row) continue;
    for (size_t i = 0; i < rig_.sensors.size(); ++i) {
      if (!row.sensor_stamp_ns[i] || !fs::exists(DepthPath(static_cast<int>(i), row.frame), ec)) continue;
      Result<Frame> f = ReadFrame(*this, static_cast<int>(i), row);
      if (!f.ok()) {
        problem(f.status().ToString());
        continue;
      }
      report.decoded_images += 1 + !f->color.empty() + !f->mask.empty();
    }
    decoded_first = true;
  }

  const fs::path mesh_dir = dir_ / "groundtruth" / "mesh";
  if (fs::is_directory(mesh_dir, ec)) {
    int64_t first_vertices = -1;
    std::vector<int64_t> missing;
    for (const FrameRow& row : rows_) {
      const fs::path p = mesh_dir / (FrameStem(row.frame) + ".ply");
      if (!fs::exists(p, ec)) {
        missing.push_back(row.frame);
        continue;
      }
      ++report.gt_meshes;
      if (!options.deep && first_vertices >= 0) continue;
      Result<TriangleMesh> mesh = ReadPly(p.string());
      if (!mesh.ok()) {
        problem(mesh.status().ToString());
        continue;
      }
      const int64_t n = static_cast<int64_t>(mesh->num_vertices());
      if (first_vertices < 0) first_vertices = n;
      else if (n != first_vertices)
        problem(fmt::format("{}: {} vertices, but the first ground-truth mesh has {} (vertex i must be the same "
                            "material point in every frame)",
                            p.string(), n, first_vertices));
    }
    if (!missing.empty() && report.gt_meshes > 0)
      problem(fmt::format("{}: {} of {} frames have no ground-truth mesh (first missing: {}.ply)", mesh_dir.string(),
                          missing.size(), rows_.size(), FrameStem(missing.front())));
  }
  if (HasGroundTruthTrajectory()) {
    report.gt_trajectory = true;
    Result<std::vector<TimedPose>> poses = ReadGroundTruthTrajectory();
    if (!poses.ok()) {
      problem(poses.status().ToString());
    } else if (static_cast<int64_t>(poses->size()) != info_.frame_count) {
      problem(fmt::format("{}: {} poses, but the sequence has {} frames (one TUM line per frame)",
                          (dir_ / "groundtruth" / "trajectory.txt").string(), poses->size(), info_.frame_count));
    }
  }
  return report;
}

}  // namespace holocap::capture
