#include "capture/record/sequence_index.h"

#include <fmt/format.h>

#include <charconv>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>

#include "calib/rig_io.h"
#include "capture/sequence.h"
#include "core/config.h"
#include "core/file_io.h"

namespace holocap::capture {
namespace {

namespace fs = std::filesystem;

bool ParseInt(const std::string& s, int64_t* out) {
  if (s.empty()) return false;
  auto [p, ec] = std::from_chars(s.data(), s.data() + s.size(), *out);
  return ec == std::errc() && p == s.data() + s.size();
}

std::vector<std::string> Split(const std::string& line) {
  std::vector<std::string> cells;
  size_t start = 0;
  while (true) {
    const size_t c = line.find(',', start);
    cells.push_back(line.substr(start, c == std::string::npos ? std::string::npos : c - start));
    if (c == std::string::npos) break;
    start = c + 1;
  }
  return cells;
}

bool NonEmptyFile(const fs::path& p) {
  std::error_code ec;
  return fs::is_regular_file(p, ec) && fs::file_size(p, ec) > 0;
}

// Frame number of "NNNNNN.png"/".jpg" (digits only), or nullopt.
std::optional<int64_t> StemFrame(const fs::path& p) {
  const std::string stem = p.stem().string();
  int64_t f = 0;
  if (stem.size() < 6 || !ParseInt(stem, &f) || f < 0) return std::nullopt;
  return f;
}

}  // namespace

Result<RebuildIndexReport> RebuildSequenceIndex(const fs::path& dir, const RebuildIndexOptions& options) {
  RebuildIndexReport report;
  HOLOCAP_ASSIGN_OR_RETURN(calib::Rig rig, calib::LoadRig((dir / "rig.yaml").string()));
  const size_t n_sensors = rig.sensors.size();

  // sequence.yaml: keep name and fps when readable.
  SequenceInfo info;
  info.name = options.name.empty() ? dir.filename().string() : options.name;
  info.fps = options.fps;
  if (Result<Config> c = Config::Load((dir / "sequence.yaml").string()); c.ok()) {
    const ConfigNode root = c->root();
    if (auto n = root.Get<std::string>("name"); n.ok() && options.name.empty()) info.name = *n;
    if (auto f = root.Get<double>("fps"); f.ok() && *f > 0) info.fps = *f;
    if (auto fc = root.Get<int64_t>("frame_count"); fc.ok()) report.frame_count_before = *fc;
  } else {
    report.notes.push_back(fmt::format("{}: unreadable ({}); name '{}', {} fps", (dir / "sequence.yaml").string(),
                                       c.status().message(), info.name, info.fps));
  }

  // Leftover temporary files anywhere in the sequence's own folders.
  std::vector<fs::path> folders = {dir};
  for (const calib::Sensor& s : rig.sensors)
    for (const char* sub : {"depth", "color", "mask"}) folders.push_back(dir / s.id / sub);
  for (const fs::path& folder : folders) {
    std::error_code ec;
    if (!fs::is_directory(folder, ec)) continue;
    for (const auto& e : fs::directory_iterator(folder, ec)) {
      if (e.path().extension() != ".tmp") continue;
      ++report.temp_files_removed;
      if (!options.dry_run) fs::remove(e.path(), ec);
    }
  }

  auto depth_path = [&](size_t s, int64_t f) { return dir / rig.sensors[s].id / "depth" / (FrameStem(f) + ".png"); };
  std::vector<FrameRow> rows;
  const double period_ns = 1e9 / info.fps;
  std::string csv_text;
  bool header_ok = false;
  {
    std::ifstream in(dir / "frames.csv", std::ios::binary);
    if (in) {
      std::stringstream ss;
      ss << in.rdbuf();
      csv_text = ss.str();
    }
  }
  std::vector<int> column_sensor;
  if (!csv_text.empty()) {
    const size_t nl = csv_text.find('\n');
    const std::vector<std::string> header = Split(csv_text.substr(0, nl == std::string::npos ? csv_text.size() : nl));
    header_ok = nl != std::string::npos && header.size() == n_sensors + 2 && header[0] == "frame" && header[1] == "time_ns";
    for (size_t c = 2; header_ok && c < header.size(); ++c) {
      const int idx = rig.IndexOf(header[c]);
      header_ok = idx >= 0;
      column_sensor.push_back(idx);
    }
    if (header_ok) {
      size_t pos = nl + 1;
      std::string stop_reason;
      while (pos < csv_text.size()) {
        const size_t end = csv_text.find('\n', pos);
        if (end == std::string::npos) {
          report.partial_row = true;
          stop_reason = fmt::format("frames.csv: dropped a partial last row '{}'", csv_text.substr(pos));
          break;
        }
        const std::string line = csv_text.substr(pos, end - pos);
        pos = end + 1;
        if (line.empty()) continue;
        ++report.rows_before;
        const std::vector<std::string> cells = Split(line);
        FrameRow row;
        row.sensor_stamp_ns.assign(n_sensors, std::nullopt);
        bool ok = cells.size() == n_sensors + 2 && ParseInt(cells[0], &row.frame) &&
                  row.frame == static_cast<int64_t>(rows.size()) && ParseInt(cells[1], &row.time_ns);
        for (size_t c = 2; ok && c < cells.size(); ++c) {
          if (cells[c].empty()) continue;
          int64_t stamp = 0;
          ok = ParseInt(cells[c], &stamp);
          row.sensor_stamp_ns[column_sensor[c - 2]] = stamp;
        }
        if (!ok) {
          stop_reason = fmt::format("frames.csv:{}: malformed or out-of-order row '{}'", rows.size() + 2, line);
          break;
        }
        bool files = true;
        for (size_t s = 0; s < n_sensors && files; ++s)
          if (row.sensor_stamp_ns[s] && !NonEmptyFile(depth_path(s, row.frame))) {
            files = false;
            stop_reason = fmt::format("frames.csv: row {} names {}, which is missing or empty", row.frame,
                                      depth_path(s, row.frame).string());
          }
        if (!files) break;
        rows.push_back(std::move(row));
      }
      if (!stop_reason.empty()) report.notes.push_back(stop_reason + "; rows from there on are dropped");
    }
  }
  if (!header_ok) {
    report.from_files = true;
    report.notes.push_back(fmt::format("{}: missing or without a valid header; rebuilt from the depth files (stamps "
                                       "from {} fps)",
                                       (dir / "frames.csv").string(), info.fps));
    std::map<int64_t, std::vector<bool>> present;
    for (size_t s = 0; s < n_sensors; ++s) {
      std::error_code ec;
      const fs::path folder = dir / rig.sensors[s].id / "depth";
      if (!fs::is_directory(folder, ec)) continue;
      for (const auto& e : fs::directory_iterator(folder, ec))
        if (auto f = StemFrame(e.path()); f && e.path().extension() == ".png" && NonEmptyFile(e.path())) {
          auto& v = present[*f];
          v.resize(n_sensors, false);
          v[s] = true;
        }
    }
    // Contiguous from 0: a gap ends the table (later files are strays).
    for (int64_t f = 0; present.count(f); ++f) {
      FrameRow row;
      row.frame = f;
      row.time_ns = static_cast<int64_t>(f * period_ns);
      row.sensor_stamp_ns.assign(n_sensors, std::nullopt);
      for (size_t s = 0; s < n_sensors; ++s)
        if (present[f][s]) row.sensor_stamp_ns[s] = row.time_ns;
      rows.push_back(std::move(row));
    }
  }
  report.rows_kept = static_cast<int64_t>(rows.size());
  report.rows_dropped = std::max<int64_t>(0, report.rows_before - report.rows_kept);

  // Strays: image files for frames beyond the table or for dropped cells.
  for (size_t s = 0; s < n_sensors; ++s)
    for (const char* sub : {"depth", "color", "mask"}) {
      std::error_code ec;
      const fs::path folder = dir / rig.sensors[s].id / sub;
      if (!fs::is_directory(folder, ec)) continue;
      for (const auto& e : fs::directory_iterator(folder, ec)) {
        const std::optional<int64_t> f = StemFrame(e.path());
        if (!f) continue;
        const bool keep = *f < static_cast<int64_t>(rows.size()) && rows[*f].sensor_stamp_ns[s].has_value();
        if (keep) continue;
        ++report.stray_files_removed;
        report.notes.push_back(fmt::format("{}: no row for it; removed", e.path().string()));
        if (!options.dry_run) fs::remove(e.path(), ec);
      }
    }
  if (options.dry_run) return report;

  std::string csv = "frame,time_ns";
  for (const calib::Sensor& s : rig.sensors) csv += "," + s.id;
  csv += "\n";
  for (const FrameRow& r : rows) {
    csv += fmt::format("{},{}", r.frame, r.time_ns);
    for (const auto& st : r.sensor_stamp_ns) csv += st ? fmt::format(",{}", *st) : std::string(",");
    csv += "\n";
  }
  HOLOCAP_RETURN_IF_ERROR(WriteFileAtomically((dir / "frames.csv").string(), csv));
  std::string quoted = "\"";
  for (char c : info.name) {
    if (c == '"' || c == '\\') quoted += '\\';
    if (static_cast<unsigned char>(c) < 0x20) continue;
    quoted += c;
  }
  quoted += "\"";
  HOLOCAP_RETURN_IF_ERROR(WriteFileAtomically(
      (dir / "sequence.yaml").string(),
      fmt::format("format: holocap-sequence\nversion: 1\nname: {}\nfps: {}\nframe_count: {}\nworld: {{units: m, up: +y}}\n",
                  quoted, info.fps, rows.size())));
  return report;
}

}  // namespace holocap::capture
