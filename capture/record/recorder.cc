#include "capture/record/recorder.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "calib/rig_io.h"

namespace holocap::capture {
namespace {

namespace fs = std::filesystem;

bool WriteAll(int fd, const char* data, size_t size) {
  while (size > 0) {
    const ssize_t n = ::write(fd, data, size);
    if (n < 0) {
      if (errno == EINTR) continue;
      return false;
    }
    if (n == 0) {
      errno = ENOSPC;
      return false;
    }
    data += n;
    size -= static_cast<size_t>(n);
  }
  return true;
}

// <path>.tmp, then rename. No fsync here: the group commit (syncfs) covers power loss.
Status WriteFileFast(const fs::path& path, const std::vector<uchar>& bytes) {
  const std::string tmp = path.string() + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return DataLossError(fmt::format("{}: cannot create the file: {}", tmp, std::strerror(errno)));
  if (!WriteAll(fd, reinterpret_cast<const char*>(bytes.data()), bytes.size())) {
    const int err = errno;
    ::close(fd);
    ::unlink(tmp.c_str());
    return DataLossError(fmt::format("{}: write failed: {}", tmp, std::strerror(err)));
  }
  if (::close(fd) != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    return DataLossError(fmt::format("{}: close failed: {}", tmp, std::strerror(err)));
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    return DataLossError(fmt::format("{}: rename into place failed: {}", path.string(), std::strerror(err)));
  }
  return OkStatus();
}

Result<std::vector<uchar>> EncodePng(const cv::Mat& m, const fs::path& path, const std::vector<int>& params,
                                     const char* ext = ".png") {
  std::vector<uchar> buf;
  try {
    if (!cv::imencode(ext, m, buf, params))
      return InternalError(fmt::format("{}: OpenCV could not encode the image", path.string()));
  } catch (const cv::Exception& e) {
    return InternalError(fmt::format("{}: OpenCV could not encode the image: {}", path.string(), e.what()));
  }
  return buf;
}

std::string QuotedName(const std::string& name) {
  std::string quoted = "\"";
  for (char c : name) {
    if (c == '"' || c == '\\') quoted += '\\';
    if (static_cast<unsigned char>(c) < 0x20) continue;
    quoted += c;
  }
  return quoted + "\"";
}

}  // namespace

Result<std::unique_ptr<Recorder>> Recorder::Create(const fs::path& dir, const SequenceInfo& info, const calib::Rig& rig,
                                                   const RecorderOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(rig.Validate().WithContext(fmt::format("{}: cannot record", dir.string())));
  if (!(info.fps > 0)) return InvalidArgumentError(fmt::format("{}: fps must be positive, got {}", dir.string(), info.fps));
  if (options.queue_sets < 1) return InvalidArgumentError("recorder queue_sets must be >= 1");
  std::error_code ec;
  if (fs::exists(dir, ec)) {
    if (!fs::is_directory(dir, ec)) return InvalidArgumentError(fmt::format("{}: exists and is not a folder", dir.string()));
    if (!fs::is_empty(dir, ec) && !options.overwrite)
      return InvalidArgumentError(
          fmt::format("{}: the folder is not empty (choose a new folder, or allow overwriting)", dir.string()));
    if (options.overwrite)
      for (const auto& e : fs::directory_iterator(dir, ec)) fs::remove_all(e.path(), ec);
  }
  auto mkdirs = [](const fs::path& p) -> Status {
    std::error_code e;
    fs::create_directories(p, e);
    if (e) return DataLossError(fmt::format("{}: cannot create the folder: {}", p.string(), e.message()));
    return OkStatus();
  };
  HOLOCAP_RETURN_IF_ERROR(mkdirs(dir));
  for (const calib::Sensor& s : rig.sensors) {
    HOLOCAP_RETURN_IF_ERROR(mkdirs(dir / s.id / "depth"));
    HOLOCAP_RETURN_IF_ERROR(mkdirs(dir / s.id / "color"));
  }
  HOLOCAP_RETURN_IF_ERROR(calib::SaveRig(rig, (dir / "rig.yaml").string()));
  auto rec = std::unique_ptr<Recorder>(new Recorder());
  rec->dir_ = dir;
  rec->info_ = info;
  rec->rig_ = rig;
  rec->options_ = options;
  std::string header = "frame,time_ns";
  for (const calib::Sensor& s : rig.sensors) header += "," + s.id;
  header += "\n";
  const fs::path csv = dir / "frames.csv";
  rec->csv_fd_ = ::open(csv.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_APPEND | O_CLOEXEC, 0644);
  if (rec->csv_fd_ < 0) return DataLossError(fmt::format("{}: cannot create: {}", csv.string(), std::strerror(errno)));
  if (!WriteAll(rec->csv_fd_, header.data(), header.size()) || ::fsync(rec->csv_fd_) != 0)
    return DataLossError(fmt::format("{}: writing the header failed: {}", csv.string(), std::strerror(errno)));
  rec->csv_size_ = static_cast<int64_t>(header.size());
  rec->dir_fd_ = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (rec->dir_fd_ < 0) return DataLossError(fmt::format("{}: cannot open the folder: {}", dir.string(), std::strerror(errno)));
  HOLOCAP_RETURN_IF_ERROR(rec->WriteSequenceYaml(0));
  HOLOCAP_RETURN_IF_ERROR(rec->Sync());
  rec->thread_ = std::thread([r = rec.get()] { r->Run(); });
  return rec;
}

Recorder::~Recorder() {
  Close().IgnoreError();
  if (csv_fd_ >= 0) ::close(csv_fd_);
  if (dir_fd_ >= 0) ::close(dir_fd_);
}

bool Recorder::Submit(FrameSet set) {
  {
    std::lock_guard lock(mu_);
    ++stats_.submitted;
    if (stopped_ || closing_) {
      ++stats_.dropped_stopped;
      return false;
    }
    if (queue_.size() >= options_.queue_sets) {
      ++stats_.dropped_queue_full;
      return false;
    }
    queue_.push_back(std::move(set));
  }
  cv_.notify_one();
  return true;
}

void Recorder::set_ack_callback(std::function<void(int64_t)> callback) {
  std::lock_guard lock(mu_);
  ack_ = std::move(callback);
}

Status Recorder::Close() {
  {
    std::lock_guard lock(mu_);
    closing_ = true;
  }
  cv_.notify_one();
  if (thread_.joinable()) thread_.join();
  std::lock_guard lock(mu_);
  return error_;
}

RecorderStats Recorder::stats() const {
  std::lock_guard lock(mu_);
  RecorderStats s = stats_;
  s.queue_depth = queue_.size();
  s.stopped = stopped_;
  return s;
}

Status Recorder::error() const {
  std::lock_guard lock(mu_);
  return error_;
}

void Recorder::Fail(Status status) {
  std::lock_guard lock(mu_);
  if (error_.ok()) error_ = std::move(status);
  stopped_ = true;
  stats_.dropped_stopped += static_cast<int64_t>(queue_.size());
  queue_.clear();
}

void Recorder::Run() {
  using Clock = std::chrono::steady_clock;
  auto last_sync = Clock::now();
  int64_t frame = 0;
  bool dirty = false;
  while (true) {
    FrameSet set;
    {
      std::unique_lock lock(mu_);
      const auto wait = options_.sync_interval_ms > 0 ? std::chrono::milliseconds(options_.sync_interval_ms)
                                                      : std::chrono::milliseconds(1000);
      cv_.wait_for(lock, wait, [&] { return !queue_.empty() || closing_ || stopped_; });
      if (stopped_) return;
      if (queue_.empty() && closing_) break;
      if (!queue_.empty()) {
        set = std::move(queue_.front());
        queue_.pop_front();
      } else {
        set.index = -1;  // timer tick
      }
    }
    if (set.index != -1) {
      Status s = WriteSet(set, frame);
      if (!s.ok()) {
        Fail(std::move(s));
        return;
      }
      std::function<void(int64_t)> ack;
      {
        std::lock_guard lock(mu_);
        ++stats_.acknowledged;
        ack = ack_;
      }
      if (ack) ack(frame);
      ++frame;
      dirty = true;
    }
    if (dirty && options_.sync_interval_ms > 0 &&
        Clock::now() - last_sync >= std::chrono::milliseconds(options_.sync_interval_ms)) {
      Status s = Sync();
      if (!s.ok()) {
        Fail(std::move(s));
        return;
      }
      last_sync = Clock::now();
      dirty = false;
    }
  }
  if (dirty) {
    Status s = Sync();
    if (!s.ok()) Fail(std::move(s));
  }
  std::lock_guard lock(mu_);
  stopped_ = true;
}

Status Recorder::WriteSet(const FrameSet& set, int64_t frame) {
  if (options_.min_free_bytes > 0) {
    struct statvfs st {};
    if (::statvfs(dir_.c_str(), &st) == 0) {
      const int64_t free_bytes = static_cast<int64_t>(st.f_bavail) * static_cast<int64_t>(st.f_frsize);
      if (free_bytes < options_.min_free_bytes)
        return ResourceExhaustedError(fmt::format(
            "{}: only {} bytes free, below the recorder's min_free_bytes {}: recording stopped (free space or record "
            "elsewhere)",
            dir_.string(), free_bytes, options_.min_free_bytes));
    }
  }
  const std::string stem = FrameStem(frame);
  std::vector<std::optional<int64_t>> stamps(rig_.sensors.size());
  std::vector<fs::path> written;
  auto undo = [&] {
    std::error_code ec;
    for (const fs::path& p : written) fs::remove(p, ec);
  };
  auto put = [&](const fs::path& path, Result<std::vector<uchar>> bytes) -> Status {
    if (!bytes.ok()) return bytes.status();
    Status s = WriteFileFast(path, *bytes);
    if (!s.ok()) return s;
    written.push_back(path);
    std::lock_guard lock(mu_);
    stats_.bytes_written += static_cast<int64_t>(bytes->size());
    return OkStatus();
  };
  for (const Frame& f : set.frames) {
    if (f.sensor_index < 0 || f.sensor_index >= static_cast<int>(rig_.sensors.size()) || stamps[f.sensor_index]) {
      undo();
      return InvalidArgumentError(fmt::format("frame set {}: sensor index {} is invalid or repeated", frame, f.sensor_index));
    }
    const calib::Sensor& s = rig_.sensors[f.sensor_index];
    if (f.depth.width() != s.depth.width || f.depth.height() != s.depth.height || f.depth.unit_m != s.depth_unit_m ||
        (!f.color.empty() && (f.color.width() != s.color.width || f.color.height() != s.color.height))) {
      undo();
      return InvalidArgumentError(fmt::format(
          "frame set {} sensor '{}': depth {}x{} ({} m) / colour {}x{} do not match the rig's {}x{} ({} m) / {}x{}", frame,
          s.id, f.depth.width(), f.depth.height(), f.depth.unit_m, f.color.width(), f.color.height(), s.depth.width,
          s.depth.height, s.depth_unit_m, s.color.width, s.color.height));
    }
    const fs::path base = dir_ / s.id;
    const cv::Mat depth(f.depth.height(), f.depth.width(), CV_16UC1, const_cast<uint16_t*>(f.depth.counts.data()));
    const fs::path dpath = base / "depth" / (stem + ".png");
    Status st = put(dpath, EncodePng(depth, dpath, {cv::IMWRITE_PNG_COMPRESSION, 1}));
    if (st.ok() && !f.color.empty()) {
      const cv::Mat rgb(f.color.height(), f.color.width(), CV_8UC3, const_cast<Rgb8*>(f.color.data()));
      cv::Mat bgr;
      cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
      const fs::path cpath = base / "color" / (stem + (options_.color_jpeg ? ".jpg" : ".png"));
      st = options_.color_jpeg ? put(cpath, EncodePng(bgr, cpath, {cv::IMWRITE_JPEG_QUALITY, 90}, ".jpg"))
                               : put(cpath, EncodePng(bgr, cpath, {cv::IMWRITE_PNG_COMPRESSION, 1}));
    }
    if (st.ok() && !f.mask.empty()) {
      std::error_code ec;
      fs::create_directories(base / "mask", ec);
      const cv::Mat m(f.mask.height(), f.mask.width(), CV_8UC1, const_cast<uint8_t*>(f.mask.data()));
      const fs::path mpath = base / "mask" / (stem + ".png");
      st = put(mpath, EncodePng(m, mpath, {cv::IMWRITE_PNG_COMPRESSION, 1}));
    }
    if (!st.ok()) {
      undo();
      return st;
    }
    stamps[f.sensor_index] = f.stamp_ns;
  }
  std::string row = fmt::format("{},{}", frame, set.rig_time_ns);
  for (const auto& s : stamps) row += s ? fmt::format(",{}", *s) : std::string(",");
  row += "\n";
  const fs::path csv = dir_ / "frames.csv";
  if (!WriteAll(csv_fd_, row.data(), row.size())) {
    const int err = errno;
    if (::ftruncate(csv_fd_, csv_size_) != 0) {}  // drop a partial row; the file stays a valid table
    undo();
    return DataLossError(fmt::format("{}: appending row {} failed: {}", csv.string(), frame, std::strerror(err)));
  }
  Status y = WriteSequenceYaml(frame + 1);
  if (!y.ok()) {
    if (::ftruncate(csv_fd_, csv_size_) != 0) {}
    undo();
    return y;
  }
  csv_size_ += static_cast<int64_t>(row.size());
  return OkStatus();
}

Status Recorder::WriteSequenceYaml(int64_t frames) {
  const std::string yaml = fmt::format(
      "format: holocap-sequence\nversion: 1\nname: {}\nfps: {}\nframe_count: {}\nworld: {{units: m, up: +y}}\n",
      QuotedName(info_.name), info_.fps, frames);
  return WriteFileFast(dir_ / "sequence.yaml", std::vector<uchar>(yaml.begin(), yaml.end()));
}

Status Recorder::Sync() {
  // One syncfs for everything written since the last one (images, renames, rows). Never retried.
  if (::syncfs(dir_fd_) != 0) {
    return DataLossError(fmt::format("{}: syncfs failed: {}; recording stopped (data since the last sync may be lost "
                                     "on power failure)",
                                     dir_.string(), std::strerror(errno)));
  }
  std::lock_guard lock(mu_);
  ++stats_.syncs;
  return OkStatus();
}

}  // namespace holocap::capture
