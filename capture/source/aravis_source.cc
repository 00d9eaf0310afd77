#include "capture/source/aravis_source.h"

#include <arpa/inet.h>
#include <arv.h>
#include <fmt/format.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstring>
#include <mutex>
#include <thread>

namespace holocap::capture {
namespace {

using Clock = std::chrono::steady_clock;

struct StreamConfig {
  std::string device_id;
  int width = 0, height = 0;
  bool depth = true;  // Mono16; else colour (RGB8, or Mono8)
  double fps = 0;     // 0: leave the camera's rate
  int packet_size = 0;
  int buffers = 16;
};

std::string TakeError(GError** error) {
  if (*error == nullptr) return "unknown error";
  std::string m = (*error)->message;
  g_clear_error(error);
  return m;
}

// A GVCP discovery command sent straight to `address`:3956; true when a discovery ack comes back
// within `timeout_ms`. Used before re-opening a lost camera, because arv_camera_new on a dead
// address blocks in GVCP retries for seconds.
bool GvcpAnswers(const std::string& address, int timeout_ms) {
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_port = htons(3956);
  if (::inet_pton(AF_INET, address.c_str(), &to.sin_addr) != 1) return true;  // not an IPv4 address: just try
  const int fd = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return true;
  // GVCP header: key 0x42, flags 0x11 (ack required, broadcast ack allowed), DISCOVERY_CMD 0x0002,
  // length 0, request id 1.
  const uint8_t cmd[8] = {0x42, 0x11, 0x00, 0x02, 0x00, 0x00, 0x00, 0x01};
  bool ok = false;
  if (::sendto(fd, cmd, sizeof cmd, 0, reinterpret_cast<const sockaddr*>(&to), sizeof to) == sizeof cmd) {
    pollfd p{fd, POLLIN, 0};
    uint8_t ack[600];
    if (::poll(&p, 1, timeout_ms) == 1) {
      const ssize_t n = ::recv(fd, ack, sizeof ack, 0);
      ok = n >= 8 && ack[2] == 0x00 && ack[3] == 0x03;  // DISCOVERY_ACK
    }
  }
  ::close(fd);
  return ok;
}

// One camera and its stream.
class AravisStream {
 public:
  explicit AravisStream(StreamConfig config) : config_(std::move(config)) {}
  ~AravisStream() { Release(/*background=*/false); }

  Status Open() {
    GError* error = nullptr;
    const std::string name = address_.empty() ? config_.device_id : address_;
    ArvCamera* camera = arv_camera_new(name.c_str(), &error);
    if (camera == nullptr)
      return UnavailableError(fmt::format("aravis:{}: cannot open the camera: {}", config_.device_id, TakeError(&error)));
    auto fail = [&](const char* what) {
      const std::string m = TakeError(&error);
      g_object_unref(camera);
      return UnavailableError(fmt::format("aravis:{}: {}: {}", config_.device_id, what, m));
    };
    if (address_.empty() && arv_camera_is_gv_device(camera)) {
      ArvDevice* dev = arv_camera_get_device(camera);
      GSocketAddress* sa = arv_gv_device_get_device_address(ARV_GV_DEVICE(dev));
      if (sa != nullptr) {
        char* s = g_inet_address_to_string(g_inet_socket_address_get_address(G_INET_SOCKET_ADDRESS(sa)));
        address_ = s;
        g_free(s);
      }
    }
    arv_camera_set_pixel_format(camera, config_.depth ? ARV_PIXEL_FORMAT_MONO_16 : ARV_PIXEL_FORMAT_RGB_8_PACKED, &error);
    if (error != nullptr && !config_.depth) {
      g_clear_error(&error);
      arv_camera_set_pixel_format(camera, ARV_PIXEL_FORMAT_MONO_8, &error);
    }
    if (error != nullptr) return fail(config_.depth ? "cannot set PixelFormat Mono16" : "cannot set PixelFormat RGB8 or Mono8");
    arv_camera_set_region(camera, 0, 0, config_.width, config_.height, &error);
    if (error != nullptr) return fail(fmt::format("cannot set the region {}x{}", config_.width, config_.height).c_str());
    if (config_.fps > 0) {
      arv_camera_set_frame_rate(camera, config_.fps, &error);
      if (error != nullptr) return fail("cannot set AcquisitionFrameRate");
    }
    if (config_.packet_size > 0 && arv_camera_is_gv_device(camera)) {
      arv_camera_gv_set_packet_size(camera, config_.packet_size, &error);
      if (error != nullptr) return fail("cannot set GevSCPSPacketSize");
    }
    arv_camera_set_acquisition_mode(camera, ARV_ACQUISITION_MODE_CONTINUOUS, &error);
    if (error != nullptr) return fail("cannot set continuous acquisition");
    const guint payload = arv_camera_get_payload(camera, &error);
    if (error != nullptr) return fail("cannot read the payload size");
    ArvStream* stream = arv_camera_create_stream(camera, nullptr, nullptr, &error);
    if (stream == nullptr) return fail("cannot create the stream");
    if (ARV_IS_GV_STREAM(stream))
      g_object_set(stream, "packet-resend", ARV_GV_STREAM_PACKET_RESEND_ALWAYS, "socket-buffer",
                   ARV_GV_STREAM_SOCKET_BUFFER_AUTO, nullptr);
    for (int i = 0; i < config_.buffers; ++i) arv_stream_push_buffer(stream, arv_buffer_new(payload, nullptr));
    control_lost_ = false;
    g_signal_connect(arv_camera_get_device(camera), "control-lost", G_CALLBACK(&AravisStream::OnControlLost), this);
    arv_camera_start_acquisition(camera, &error);
    if (error != nullptr) {
      g_object_unref(stream);
      return fail("cannot start the acquisition");
    }
    {
      std::lock_guard lock(ptr_mu_);
      camera_ = camera;
      stream_ = stream;
    }
    last_frame_id_ = 0;
    return OkStatus();
  }

  bool open() const { return camera_ != nullptr; }
  // False when the camera was found at an IPv4 address before and does not answer there now.
  bool Reachable() const { return address_.empty() || GvcpAnswers(address_, 20); }
  bool control_lost() const { return control_lost_; }

  // Releases the camera; `background`: on a detached thread (a dead GigE device blocks there).
  void Release(bool background) {
    ArvCamera* camera = nullptr;
    ArvStream* stream = nullptr;
    {
      // health() reads the stream's infos from another thread: swap the pointers under the lock.
      std::lock_guard lock(ptr_mu_);
      if (camera_ == nullptr) return;
      CollectCounters();
      camera = camera_;
      stream = stream_;
      camera_ = nullptr;
      stream_ = nullptr;
    }
    g_signal_handlers_disconnect_by_data(arv_camera_get_device(camera), this);
    // A lost camera is not told to stop: the command would go to whatever answers at its address
    // later (a restarted camera) and stop that one.
    auto release = [camera, stream, lost = background] {
      if (!lost) {
        GError* error = nullptr;
        arv_camera_stop_acquisition(camera, &error);
        g_clear_error(&error);
      }
      g_object_unref(stream);
      g_object_unref(camera);
    };
    if (background)
      std::thread(release).detach();
    else
      release();
  }

  // Drops the frames queued since the acquisition started (before anyone read): they are stale
  // for live sync. Frame-id gap counting restarts after them. Returns how many were dropped.
  int64_t Flush() {
    int64_t n = 0;
    while (ArvBuffer* b = arv_stream_try_pop_buffer(stream_)) {
      arv_stream_push_buffer(stream_, b);
      ++n;
    }
    last_frame_id_ = 0;
    return n;
  }

  ArvBuffer* Pop(int64_t timeout_us) { return arv_stream_timeout_pop_buffer(stream_, static_cast<guint64>(timeout_us)); }
  void Push(ArvBuffer* b) { arv_stream_push_buffer(stream_, b); }

  // Frame-id gaps (16-bit GEV ids wrap 65535 → 1; 0 is not a valid id).
  int64_t Gap(guint64 id) {
    int64_t gap = 0;
    if (last_frame_id_ != 0 && id != 0) {
      guint64 expected = last_frame_id_ + 1;
      if (last_frame_id_ == 65535 && id < 65535) expected = 1;
      if (id > expected) gap = static_cast<int64_t>(id - expected);
      else if (id < expected && expected != 1) gap = 0;  // restarted counting: not a loss we can measure
    }
    last_frame_id_ = id;
    return gap;
  }

  // Aravis' stream infos, accumulated across reconnects. Called with ptr_mu_ held.
  void CollectCounters() {
    if (stream_ == nullptr) return;
    const guint n = arv_stream_get_n_infos(stream_);
    for (guint i = 0; i < n; ++i) {
      if (arv_stream_get_info_type(stream_, i) != G_TYPE_UINT64) continue;
      const char* name = arv_stream_get_info_name(stream_, i);
      current_[std::string("aravis_") + name] = static_cast<int64_t>(arv_stream_get_info_uint64(stream_, i));
    }
    for (auto& [k, v] : current_) totals_[k] += v;
    current_.clear();
  }
  std::map<std::string, int64_t> Counters() {
    std::lock_guard lock(ptr_mu_);
    std::map<std::string, int64_t> out = totals_;
    if (stream_ != nullptr) {
      const guint n = arv_stream_get_n_infos(stream_);
      for (guint i = 0; i < n; ++i)
        if (arv_stream_get_info_type(stream_, i) == G_TYPE_UINT64)
          out[std::string("aravis_") + arv_stream_get_info_name(stream_, i)] +=
              static_cast<int64_t>(arv_stream_get_info_uint64(stream_, i));
    }
    return out;
  }

  const StreamConfig& config() const { return config_; }

 private:
  static void OnControlLost(ArvDevice*, gpointer self) { static_cast<AravisStream*>(self)->control_lost_ = true; }

  StreamConfig config_;
  std::string address_;
  ArvCamera* camera_ = nullptr;
  ArvStream* stream_ = nullptr;
  std::atomic<bool> control_lost_{false};
  guint64 last_frame_id_ = 0;
  std::map<std::string, int64_t> totals_, current_;
  std::mutex ptr_mu_;  // camera_/stream_ swaps (reader thread) against Counters() (any thread)
};

class AravisSource final : public SensorSource {
 public:
  AravisSource(std::string uri, int sensor_index, double unit_m, std::unique_ptr<AravisStream> depth,
               std::unique_ptr<AravisStream> color, int64_t lost_after_ms, int64_t retry_ms, double fps)
      : uri_(std::move(uri)),
        sensor_index_(sensor_index),
        unit_m_(unit_m),
        depth_(std::move(depth)),
        color_(std::move(color)),
        lost_after_(std::chrono::milliseconds(lost_after_ms)),
        retry_(std::chrono::milliseconds(retry_ms)),
        half_period_ns_(fps > 0 ? static_cast<int64_t>(0.5e9 / fps) : 16'666'666) {}
  ~AravisSource() override { Stop(); }

  Status Start() override {
    HOLOCAP_RETURN_IF_ERROR(depth_->Open());
    if (color_) HOLOCAP_RETURN_IF_ERROR(color_->Open());
    last_frame_ = Clock::now();
    flush_ = true;
    std::lock_guard lock(mu_);
    health_.connected = true;
    return OkStatus();
  }

  void Stop() override {
    depth_->Release(false);
    if (color_) color_->Release(false);
  }

  Result<SourceRead> Read(std::chrono::milliseconds timeout) override {
    const auto now = Clock::now();
    if (!depth_->open() || (color_ && !color_->open())) {
      if (now >= next_retry_) {
        next_retry_ = now + retry_;
        Status s = depth_->open() ? OkStatus()
                   : depth_->Reachable() ? depth_->Open()
                                         : UnavailableError("no GVCP answer");
        if (s.ok() && color_ && !color_->open()) s = color_->Reachable() ? color_->Open() : UnavailableError("no answer");
        if (s.ok()) {
          flush_ = true;
          last_frame_ = Clock::now();
          std::lock_guard lock(mu_);
          health_.connected = true;
          ++health_.reconnects;
        }
      }
      if (!depth_->open() || (color_ && !color_->open())) {
        std::this_thread::sleep_for(std::min<std::chrono::milliseconds>(timeout, retry_));
        return SourceRead{ReadOutcome::kDisconnected, {}};
      }
    }
    if (flush_) {
      flush_ = false;
      // Frames queued before this (re)start: stale. last_stamp_ stays, so the periods a stall
      // long enough to reconnect cost are counted as stamp gaps when the camera's clock ran on.
      const int64_t n = depth_->Flush() + (color_ ? color_->Flush() : 0);
      std::lock_guard lock(mu_);
      health_.counters["flushed"] += n;
    }
    ArvBuffer* buffer = depth_->Pop(std::chrono::duration_cast<std::chrono::microseconds>(timeout).count());
    if (buffer == nullptr) {
      if (depth_->control_lost() || Clock::now() - last_frame_ > lost_after_) {
        Lose();
        return SourceRead{ReadOutcome::kDisconnected, {}};
      }
      return SourceRead{ReadOutcome::kTimeout, {}};
    }
    SourceRead out;
    const bool ok = arv_buffer_get_status(buffer) == ARV_BUFFER_STATUS_SUCCESS;
    if (ok) {
      Frame& f = out.frame;
      f.sensor_index = sensor_index_;
      f.stamp_ns = static_cast<int64_t>(arv_buffer_get_timestamp(buffer));
      if (f.stamp_ns == 0) f.stamp_ns = static_cast<int64_t>(arv_buffer_get_system_timestamp(buffer));
      const int64_t gap = depth_->Gap(arv_buffer_get_frame_id(buffer));
      // Periods the camera skipped without numbering them (a stalled producer): stamp jumps.
      int64_t skipped = 0;
      if (last_stamp_ != 0 && half_period_ns_ > 0) {
        const int64_t dt = f.stamp_ns - last_stamp_;
        // A camera that restarted its clock (dt < 0) or came back after more than a minute
        // says nothing about the periods in between.
        if (dt > 3 * half_period_ns_ && dt < 60'000'000'000) skipped = (dt + half_period_ns_) / (2 * half_period_ns_) - 1;
      }
      last_stamp_ = f.stamp_ns;
      size_t size = 0;
      const void* data = arv_buffer_get_data(buffer, &size);
      const int w = arv_buffer_get_image_width(buffer), h = arv_buffer_get_image_height(buffer);
      const ArvPixelFormat pf = arv_buffer_get_image_pixel_format(buffer);
      const StreamConfig& c = depth_->config();
      if (pf != ARV_PIXEL_FORMAT_MONO_16 || w != c.width || h != c.height || size < static_cast<size_t>(w) * h * 2) {
        depth_->Push(buffer);
        return DeviceError(fmt::format("{}: the camera sent {}x{} pixel format 0x{:08x}, expected {}x{} Mono16", uri_, w,
                                       h, static_cast<uint32_t>(pf), c.width, c.height));
      }
      f.depth.unit_m = unit_m_;
      f.depth.counts = Image<uint16_t>(w, h);
      std::memcpy(f.depth.counts.data(), data, static_cast<size_t>(w) * h * 2);
      out.outcome = ReadOutcome::kFrame;
      last_frame_ = Clock::now();
      std::lock_guard lock(mu_);
      ++health_.frames;
      health_.counters["frame_id_gaps"] += gap;
      health_.counters["stamp_gaps"] += skipped;
    } else {
      std::lock_guard lock(mu_);
      ++health_.incomplete;
      out.outcome = ReadOutcome::kTimeout;
    }
    depth_->Push(buffer);
    if (out.outcome == ReadOutcome::kFrame && color_) PairColor(&out.frame);
    return out;
  }

  SourceHealth health() const override {
    std::lock_guard lock(mu_);
    SourceHealth h = health_;
    for (auto& [k, v] : depth_->Counters()) h.counters[k] += v;
    if (color_)
      for (auto& [k, v] : color_->Counters()) h.counters["color_" + k] += v;
    return h;
  }
  const std::string& uri() const override { return uri_; }

 private:
  void Lose() {
    depth_->Release(/*background=*/true);
    if (color_) color_->Release(true);
    next_retry_ = Clock::now();
    std::lock_guard lock(mu_);
    health_.connected = false;
    ++health_.disconnects;
  }

  // The colour frame nearest in time, within half a period; none: the frame has no colour.
  void PairColor(Frame* f) {
    const StreamConfig& c = color_->config();
    for (int tries = 0; tries < 4; ++tries) {
      ArvBuffer* b = color_->Pop(tries == 0 ? half_period_ns_ / 1000 : 0);
      if (b == nullptr) return;
      const int64_t stamp = static_cast<int64_t>(arv_buffer_get_timestamp(b));
      const bool ok = arv_buffer_get_status(b) == ARV_BUFFER_STATUS_SUCCESS;
      if (ok && std::llabs(stamp - f->stamp_ns) <= half_period_ns_) {
        size_t size = 0;
        const uint8_t* data = static_cast<const uint8_t*>(arv_buffer_get_data(b, &size));
        const ArvPixelFormat pf = arv_buffer_get_image_pixel_format(b);
        const size_t n = static_cast<size_t>(c.width) * c.height;
        if (arv_buffer_get_image_width(b) == c.width && arv_buffer_get_image_height(b) == c.height) {
          if (pf == ARV_PIXEL_FORMAT_RGB_8_PACKED && size >= n * 3) {
            f->color = ColorImage(c.width, c.height);
            std::memcpy(f->color.data(), data, n * 3);
          } else if (pf == ARV_PIXEL_FORMAT_MONO_8 && size >= n) {
            f->color = ColorImage(c.width, c.height);
            for (size_t i = 0; i < n; ++i) f->color.pixels()[i] = {data[i], data[i], data[i]};
          }
        }
        color_->Push(b);
        return;
      }
      color_->Push(b);
      if (stamp > f->stamp_ns) return;  // the next colour frame belongs to a later depth frame
    }
  }

  std::string uri_;
  int sensor_index_;
  double unit_m_;
  std::unique_ptr<AravisStream> depth_, color_;
  std::chrono::milliseconds lost_after_, retry_;
  int64_t half_period_ns_;
  Clock::time_point last_frame_, next_retry_;
  bool flush_ = false;
  int64_t last_stamp_ = 0;  // drop what queued up before the first Read() after (re)opening
  mutable std::mutex mu_;
  SourceHealth health_;
};

Result<StreamConfig> ConfigFrom(const SourceUri& uri, int width, int height, bool depth) {
  HOLOCAP_RETURN_IF_ERROR(uri.CheckKnownParams({"fps", "packet_size", "buffers", "lost_after_ms", "retry_ms"}));
  StreamConfig c;
  c.device_id = uri.target;
  c.width = width;
  c.height = height;
  c.depth = depth;
  HOLOCAP_ASSIGN_OR_RETURN(c.fps, uri.DoubleParam("fps", 0));
  HOLOCAP_ASSIGN_OR_RETURN(int64_t ps, uri.IntParam("packet_size", 0));
  HOLOCAP_ASSIGN_OR_RETURN(int64_t nb, uri.IntParam("buffers", 16));
  if (ps < 0 || ps > 65000 || nb < 2 || nb > 1024 || c.fps < 0)
    return InvalidArgumentError(fmt::format("source '{}': packet_size in [0, 65000], buffers in [2, 1024], fps >= 0",
                                            uri.text));
  c.packet_size = static_cast<int>(ps);
  c.buffers = static_cast<int>(nb);
  return c;
}

}  // namespace

Result<std::unique_ptr<SensorSource>> OpenAravisSource(const SensorSourceSpec& spec, const calib::Sensor& sensor,
                                                       int sensor_index) {
  HOLOCAP_ASSIGN_OR_RETURN(StreamConfig dc, ConfigFrom(spec.depth, sensor.depth.width, sensor.depth.height, true));
  HOLOCAP_ASSIGN_OR_RETURN(int64_t lost_after_ms, spec.depth.IntParam("lost_after_ms", 200));
  HOLOCAP_ASSIGN_OR_RETURN(int64_t retry_ms, spec.depth.IntParam("retry_ms", 50));
  if (lost_after_ms < 1 || retry_ms < 1)
    return InvalidArgumentError(fmt::format("source '{}': lost_after_ms and retry_ms must be >= 1", spec.depth.text));
  std::unique_ptr<AravisStream> color;
  if (spec.color) {
    if (spec.color->scheme != "aravis")
      return InvalidArgumentError(fmt::format("source '{}': an aravis depth stream needs an aravis colour stream, got "
                                              "'{}'",
                                              spec.depth.text, spec.color->text));
    HOLOCAP_ASSIGN_OR_RETURN(StreamConfig cc, ConfigFrom(*spec.color, sensor.color.width, sensor.color.height, false));
    color = std::make_unique<AravisStream>(cc);
  }
  std::string uri = spec.depth.text + (spec.color ? " + " + spec.color->text : "");
  return std::unique_ptr<SensorSource>(new AravisSource(uri, sensor_index, sensor.depth_unit_m,
                                                        std::make_unique<AravisStream>(dc), std::move(color),
                                                        lost_after_ms, retry_ms, dc.fps));
}

std::vector<std::string> ListAravisDevices() {
  arv_update_device_list();
  std::vector<std::string> out;
  const unsigned n = arv_get_n_devices();
  for (unsigned i = 0; i < n; ++i) {
    const char* id = arv_get_device_id(i);
    const char* addr = arv_get_device_address(i);
    out.push_back(fmt::format("{} ({})", id ? id : "?", addr ? addr : "?"));
  }
  return out;
}

}  // namespace holocap::capture
