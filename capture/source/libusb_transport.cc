// UsbTransport over libusb 1.0: synchronous bulk reads, or asynchronous isochronous transfers;
// hotplug callbacks where supported; control transfers (UVC probe/commit) synchronous with
// libusb_control_transfer, a STALL (LIBUSB_ERROR_PIPE) reported as kDeviceError. All libusb events of a transport (transfer completions,
// hotplug) are handled on the thread that calls Next() / TakeHotplugEvents() / Close(): there
// is no event thread, so the callbacks need no locks beyond the hotplug list's.
//
// Isochronous streaming (StartStream with kIsochronous): the interface's alternate setting is
// selected (libusb_set_interface_alt_setting), then `transfers` transfers of `packets` packets
// each are allocated (libusb_alloc_transfer), filled (libusb_fill_iso_transfer,
// libusb_set_iso_packet_lengths with the alternate setting's bytes per interval) and submitted.
// A completed transfer's packets (iso_packet_desc[i].status and .actual_length) are copied into
// a bounded queue and the transfer is resubmitted at once; when Next() falls behind, the oldest
// queued transfer gives way to a kOverrun marker. Stopping (Close, Reset, a new StartStream)
// cancels every transfer and handles events until each callback has run (bounded at 2 s; a
// transfer libusb never hands back is leaked rather than freed under it), then frees them and
// selects alternate setting 0. A device removed while streaming completes its transfers with
// LIBUSB_TRANSFER_NO_DEVICE: they are not resubmitted, and Next() reports kNoDevice.
//
// libusb 1.0.26's libusb_get_max_iso_packet_size looks at the first alternate setting that has
// the endpoint only (libusb_get_max_alt_packet_size came in 1.0.27), so DescribeEndpoint reads
// each alternate setting's bytes per interval from the descriptors (wMaxPacketSize bits 0..10 ×
// (1 + bits 11..12); SuperSpeed: the companion descriptor's wBytesPerInterval);
// libusb_get_max_iso_packet_size is the fallback when the config carries no packet size.
#include <fmt/format.h>
#include <libusb.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <deque>
#include <mutex>

#include "capture/source/usb_transport.h"

namespace holocap::capture {
namespace {

Status LibusbStatus(int r, const std::string& what) {
  const std::string m = fmt::format("{}: {}", what, libusb_error_name(r));
  if (r == LIBUSB_ERROR_NO_DEVICE || r == LIBUSB_ERROR_NOT_FOUND) return NotFoundError(m + " (the device is gone)");
  if (r == LIBUSB_ERROR_BUSY || r == LIBUSB_ERROR_ACCESS) return UnavailableError(m + " (in use? permissions? udev rule?)");
  return DeviceError(m);
}

class LibusbTransport final : public UsbTransport {
 public:
  ~LibusbTransport() override {
    Close();
    if (hotplug_registered_) libusb_hotplug_deregister_callback(ctx_, hotplug_);
    if (ctx_ != nullptr) libusb_exit(ctx_);
  }

  Status Init() {
    const int r = libusb_init(&ctx_);
    if (r != 0) {
      ctx_ = nullptr;
      return UnavailableError(fmt::format("libusb_init failed: {} (is /dev/bus/usb there?)", libusb_error_name(r)));
    }
    if (libusb_has_capability(LIBUSB_CAP_HAS_HOTPLUG)) {
      hotplug_registered_ =
          libusb_hotplug_register_callback(
              ctx_,
              static_cast<libusb_hotplug_event>(LIBUSB_HOTPLUG_EVENT_DEVICE_ARRIVED | LIBUSB_HOTPLUG_EVENT_DEVICE_LEFT),
              LIBUSB_HOTPLUG_NO_FLAGS, LIBUSB_HOTPLUG_MATCH_ANY, LIBUSB_HOTPLUG_MATCH_ANY, LIBUSB_HOTPLUG_MATCH_ANY,
              &LibusbTransport::OnHotplug, this, &hotplug_) == LIBUSB_SUCCESS;
    }
    return OkStatus();
  }

  std::vector<UsbDeviceInfo> Enumerate() override {
    std::vector<UsbDeviceInfo> out;
    libusb_device** list = nullptr;
    const ssize_t n = libusb_get_device_list(ctx_, &list);
    for (ssize_t i = 0; i < n; ++i) out.push_back(Describe(list[i], /*read_serial=*/true));
    if (list != nullptr) libusb_free_device_list(list, 1);
    return out;
  }

  Status Open(const UsbDeviceInfo& want) override {
    Close();
    libusb_device** list = nullptr;
    const ssize_t n = libusb_get_device_list(ctx_, &list);
    Status status = NotFoundError(fmt::format("USB device {:04x}:{:04x} on bus {} address {} is gone", want.vid,
                                              want.pid, want.bus, want.address));
    for (ssize_t i = 0; i < n; ++i) {
      libusb_device* d = list[i];
      if (libusb_get_bus_number(d) != want.bus || libusb_get_device_address(d) != want.address) continue;
      const int r = libusb_open(d, &handle_);
      if (r != 0) {
        handle_ = nullptr;
        status = LibusbStatus(r, fmt::format("libusb_open {:04x}:{:04x}", want.vid, want.pid));
        break;
      }
      libusb_set_auto_detach_kernel_driver(handle_, 1);
      name_ = fmt::format("{:04x}:{:04x}", want.vid, want.pid);
      status = OkStatus();
      break;
    }
    if (list != nullptr) libusb_free_device_list(list, 1);
    return status;
  }

  void Close() override {
    if (handle_ == nullptr) return;
    StopStream();
    if (claimed_ >= 0) libusb_release_interface(handle_, claimed_);
    claimed_ = -1;
    libusb_close(handle_);
    handle_ = nullptr;
  }

  Status Reset() override {
    if (handle_ == nullptr) return NotFoundError("USB reset: no device open");
    StopStream();
    const int r = libusb_reset_device(handle_);
    if (r == LIBUSB_ERROR_NOT_FOUND || r == LIBUSB_ERROR_NO_DEVICE)
      return NotFoundError("USB reset: the device re-enumerated; reopen it");
    if (r != 0) return DeviceError(fmt::format("USB reset of {} failed: {}", name_, libusb_error_name(r)));
    return OkStatus();
  }

  Result<UsbEndpointInfo> DescribeEndpoint(uint8_t endpoint) override {
    if (handle_ == nullptr) return NotFoundError("USB endpoint: no device open");
    libusb_device* dev = libusb_get_device(handle_);
    libusb_config_descriptor* cfg = nullptr;
    const int r = libusb_get_active_config_descriptor(dev, &cfg);
    if (r != 0) return LibusbStatus(r, fmt::format("reading the configuration descriptor of {}", name_));
    const int speed = libusb_get_device_speed(dev);
    const bool super = speed >= LIBUSB_SPEED_SUPER;
    UsbEndpointInfo info;
    bool found = false;
    int interval = 1;
    for (int i = 0; i < cfg->bNumInterfaces; ++i) {
      const libusb_interface& itf = cfg->interface[i];
      for (int a = 0; a < itf.num_altsetting; ++a) {
        const libusb_interface_descriptor& alt = itf.altsetting[a];
        for (int e = 0; e < alt.bNumEndpoints; ++e) {
          const libusb_endpoint_descriptor& ep = alt.endpoint[e];
          if (ep.bEndpointAddress != endpoint) continue;
          const int type = ep.bmAttributes & 0x03;
          if (!found) {
            info.type = type == LIBUSB_TRANSFER_TYPE_ISOCHRONOUS ? UsbTransferType::kIsochronous : UsbTransferType::kBulk;
            info.interface_number = alt.bInterfaceNumber;
            info.max_packet_bytes = ep.wMaxPacketSize & 0x7ff;
            interval = std::max<int>(1, ep.bInterval);
            found = true;
          }
          if (type != LIBUSB_TRANSFER_TYPE_ISOCHRONOUS) continue;
          int bytes = (ep.wMaxPacketSize & 0x7ff) * (1 + ((ep.wMaxPacketSize >> 11) & 0x3));
          libusb_ss_endpoint_companion_descriptor* comp = nullptr;
          if (super && libusb_get_ss_endpoint_companion_descriptor(ctx_, &ep, &comp) == 0) {
            bytes = comp->wBytesPerInterval;
            libusb_free_ss_endpoint_companion_descriptor(comp);
          }
          info.iso_alt_bytes.emplace_back(alt.bAlternateSetting, bytes);
        }
      }
    }
    libusb_free_config_descriptor(cfg);
    if (!found) return NotFoundError(fmt::format("no interface of {} has endpoint 0x{:02x}", name_, endpoint));
    // Service intervals per second: frames (full speed) or microframes, every 2^(bInterval-1).
    const int base = speed == LIBUSB_SPEED_LOW || speed == LIBUSB_SPEED_FULL ? 1000 : 8000;
    info.intervals_per_second =
        info.type == UsbTransferType::kIsochronous && base == 8000 ? base >> std::min(interval - 1, 12) : base;
    return info;
  }

  Status StartStream(const UsbStreamConfig& config) override {
    if (handle_ == nullptr) return NotFoundError("USB stream: no device open");
    StopStream();
    if (claimed_ != config.interface_number) {
      if (claimed_ >= 0) libusb_release_interface(handle_, claimed_);
      claimed_ = -1;
      const int c = libusb_claim_interface(handle_, config.interface_number);
      if (c != 0) return LibusbStatus(c, fmt::format("claiming interface {} of {}", config.interface_number, name_));
      claimed_ = config.interface_number;
    }
    config_ = config;
    if (config.type == UsbTransferType::kBulk) {
      buffer_.resize(config.max_payload);
      return OkStatus();
    }
    const int s = libusb_set_interface_alt_setting(handle_, config.interface_number, config.alt_setting);
    if (s != 0)
      return LibusbStatus(s, fmt::format("selecting alternate setting {} of interface {} of {}", config.alt_setting,
                                         config.interface_number, name_));
    int packet = config.packet_bytes;
    if (packet <= 0) packet = libusb_get_max_iso_packet_size(libusb_get_device(handle_), config.endpoint);
    if (packet <= 0)
      return LibusbStatus(packet, fmt::format("isochronous packet size of endpoint 0x{:02x} of {}", config.endpoint, name_));
    max_ready_ = static_cast<size_t>(std::max(4, 4 * config.transfers));
    streaming_ = true;
    for (int i = 0; i < config.transfers; ++i) {
      libusb_transfer* t = libusb_alloc_transfer(config.packets);
      if (t == nullptr) {
        StopStream();
        return ResourceExhaustedError("libusb_alloc_transfer failed (out of memory)");
      }
      transfers_.push_back(t);
      buffers_.emplace_back(static_cast<size_t>(packet) * config.packets);
      libusb_fill_iso_transfer(t, handle_, config.endpoint, buffers_.back().data(),
                               static_cast<int>(buffers_.back().size()), config.packets, &LibusbTransport::OnIso, this,
                               /*timeout=*/0);
      libusb_set_iso_packet_lengths(t, static_cast<unsigned>(packet));
      const int r = libusb_submit_transfer(t);
      if (r != 0) {
        StopStream();
        return LibusbStatus(r, fmt::format("submitting isochronous transfer {} of {} to {}", i + 1, config.transfers, name_));
      }
      ++in_flight_;
    }
    return OkStatus();
  }

  UsbTransfer Next(std::chrono::milliseconds timeout) override {
    UsbTransfer t;
    if (handle_ == nullptr) {
      t.result = UsbTransfer::Result::kNoDevice;
      return t;
    }
    if (config_.type == UsbTransferType::kIsochronous) return NextIso(timeout);
    timeval zero{0, 0};
    libusb_handle_events_timeout_completed(ctx_, &zero, nullptr);  // deliver hotplug callbacks
    int got = 0;
    const int r = libusb_bulk_transfer(handle_, config_.endpoint, buffer_.data(), static_cast<int>(buffer_.size()),
                                       &got, static_cast<unsigned>(std::max<int64_t>(1, timeout.count())));
    if (r == LIBUSB_ERROR_TIMEOUT && got == 0) t.result = UsbTransfer::Result::kTimedOut;
    else if (r == LIBUSB_ERROR_NO_DEVICE) t.result = UsbTransfer::Result::kNoDevice;
    else if (r != 0 && r != LIBUSB_ERROR_TIMEOUT) t.result = UsbTransfer::Result::kError;
    else t.data.assign(buffer_.begin(), buffer_.begin() + got);
    t.received = std::chrono::steady_clock::now();
    return t;
  }

  Result<int> Control(const UsbControlRequest& q, std::span<uint8_t> data) override {
    if (handle_ == nullptr) return NotFoundError("USB control transfer: no device open");
    if (data.size() > 0xffff) return InvalidArgumentError("USB control transfer: more than 65535 bytes");
    // A request to an interface (UVC probe/commit) needs it claimed, and uvcvideo detached
    // (auto-detach happens on the claim): usbfs would claim it implicitly, but not from a bound
    // kernel driver.
    if ((q.request_type & 0x1f) == LIBUSB_RECIPIENT_INTERFACE && claimed_ != (q.index & 0xff)) {
      if (streaming_)
        return InvalidArgumentError(fmt::format("control request to interface {} of {} while interface {} streams",
                                                q.index & 0xff, name_, claimed_));
      if (claimed_ >= 0) libusb_release_interface(handle_, claimed_);
      claimed_ = -1;
      const int c = libusb_claim_interface(handle_, q.index & 0xff);
      if (c != 0) return LibusbStatus(c, fmt::format("claiming interface {} of {}", q.index & 0xff, name_));
      claimed_ = q.index & 0xff;
    }
    const int r = libusb_control_transfer(handle_, q.request_type, q.request, q.value, q.index, data.data(),
                                          static_cast<uint16_t>(data.size()),
                                          static_cast<unsigned>(std::max<int64_t>(1, q.timeout.count())));
    if (r >= 0) return r;
    const std::string what =
        fmt::format("control request 0x{:02x} (bmRequestType 0x{:02x}, wValue 0x{:04x}, wIndex {}) to {}", q.request,
                    q.request_type, q.value, q.index, name_);
    if (r == LIBUSB_ERROR_PIPE) return DeviceError(what + ": STALL (the device refused the request)");
    if (r == LIBUSB_ERROR_TIMEOUT) return DeadlineExceededError(what + ": timed out");
    return LibusbStatus(r, what);
  }

  std::vector<UsbHotplugEvent> TakeHotplugEvents() override {
    if (hotplug_registered_) {
      timeval zero{0, 0};
      libusb_handle_events_timeout_completed(ctx_, &zero, nullptr);
    }
    std::lock_guard lock(mu_);
    std::vector<UsbHotplugEvent> out = std::move(events_);
    events_.clear();
    return out;
  }

 private:
  UsbTransfer NextIso(std::chrono::milliseconds timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (true) {
      if (!ready_.empty()) {
        UsbTransfer t = std::move(ready_.front());
        ready_.pop_front();
        return t;
      }
      UsbTransfer t;
      if (no_device_) {
        t.result = UsbTransfer::Result::kNoDevice;
        return t;
      }
      if (in_flight_ == 0) {  // every transfer failed to resubmit: the caller resets
        t.result = UsbTransfer::Result::kError;
        return t;
      }
      const auto left = std::chrono::duration_cast<std::chrono::microseconds>(deadline - std::chrono::steady_clock::now());
      if (left.count() <= 0) {
        t.result = UsbTransfer::Result::kTimedOut;
        return t;
      }
      timeval tv{static_cast<time_t>(left.count() / 1000000), static_cast<suseconds_t>(left.count() % 1000000)};
      libusb_handle_events_timeout_completed(ctx_, &tv, nullptr);
    }
  }

  void Queue(UsbTransfer t) {
    if (ready_.size() >= max_ready_) {
      // Next() fell behind: the oldest transfer gives way to an overrun marker (or, when the
      // oldest is one already, the transfer after it does).
      if (ready_.front().result == UsbTransfer::Result::kOverrun) ready_.erase(ready_.begin() + 1);
      else ready_.front() = UsbTransfer{UsbTransfer::Result::kOverrun, {}, {}};
    }
    ready_.push_back(std::move(t));
  }

  static void LIBUSB_CALL OnIso(libusb_transfer* t) {
    auto* self = static_cast<LibusbTransport*>(t->user_data);
    --self->in_flight_;
    if (self->stopping_ || t->status == LIBUSB_TRANSFER_CANCELLED) return;
    if (t->status == LIBUSB_TRANSFER_NO_DEVICE) {
      self->no_device_ = true;
      return;
    }
    UsbTransfer out;
    out.received = std::chrono::steady_clock::now();
    if (t->status == LIBUSB_TRANSFER_COMPLETED) {
      out.packets.resize(static_cast<size_t>(t->num_iso_packets));
      for (int i = 0; i < t->num_iso_packets; ++i) {
        const libusb_iso_packet_descriptor& d = t->iso_packet_desc[i];
        UsbIsoPacket& p = out.packets[static_cast<size_t>(i)];
        if (d.status != LIBUSB_TRANSFER_COMPLETED) {
          p.status = UsbIsoPacket::Status::kError;
          continue;
        }
        const uint8_t* b = libusb_get_iso_packet_buffer_simple(t, static_cast<unsigned>(i));
        p.data.assign(b, b + d.actual_length);
      }
    } else {
      out.result = UsbTransfer::Result::kError;  // error, stall, overflow, timed out
    }
    self->Queue(std::move(out));
    const int r = libusb_submit_transfer(t);
    if (r == 0) ++self->in_flight_;
    else if (r == LIBUSB_ERROR_NO_DEVICE) self->no_device_ = true;
    else self->Queue(UsbTransfer{UsbTransfer::Result::kError, {}, {}});
  }

  // Cancels and drains every isochronous transfer, frees them, selects alternate setting 0.
  void StopStream() {
    if (!streaming_) return;
    stopping_ = true;
    for (libusb_transfer* t : transfers_) libusb_cancel_transfer(t);  // NOT_FOUND for one not in flight
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(2);
    while (in_flight_ > 0 && std::chrono::steady_clock::now() < give_up) {
      timeval tv{0, 100000};
      libusb_handle_events_timeout_completed(ctx_, &tv, nullptr);
    }
    if (in_flight_ == 0) {
      for (libusb_transfer* t : transfers_) libusb_free_transfer(t);
      buffers_.clear();
    } else {
      // Freeing a transfer libusb still holds would be a use after free; leak it instead.
      spdlog::warn("libusb: {} isochronous transfers of {} not handed back after cancel; leaking them", in_flight_,
                       name_);
      leaked_buffers_.insert(leaked_buffers_.end(), std::make_move_iterator(buffers_.begin()),
                             std::make_move_iterator(buffers_.end()));
      buffers_.clear();
    }
    transfers_.clear();
    in_flight_ = 0;
    if (!no_device_ && claimed_ >= 0) libusb_set_interface_alt_setting(handle_, claimed_, 0);
    ready_.clear();
    no_device_ = false;
    stopping_ = false;
    streaming_ = false;
  }

  static UsbDeviceInfo Describe(libusb_device* d, bool read_serial) {
    UsbDeviceInfo info;
    libusb_device_descriptor desc{};
    if (libusb_get_device_descriptor(d, &desc) == 0) {
      info.vid = desc.idVendor;
      info.pid = desc.idProduct;
      libusb_device_handle* h = nullptr;
      if (read_serial && (desc.iSerialNumber != 0 || desc.iProduct != 0) && libusb_open(d, &h) == 0) {
        unsigned char buf[256];
        int n = desc.iSerialNumber == 0 ? 0 : libusb_get_string_descriptor_ascii(h, desc.iSerialNumber, buf, sizeof buf);
        if (n > 0) info.serial.assign(reinterpret_cast<char*>(buf), static_cast<size_t>(n));
        n = desc.iProduct == 0 ? 0 : libusb_get_string_descriptor_ascii(h, desc.iProduct, buf, sizeof buf);
        if (n > 0) info.product.assign(reinterpret_cast<char*>(buf), static_cast<size_t>(n));
        libusb_close(h);
      }
      // A VideoStreaming interface (class 0x0e, subclass 0x02) in the active or first config.
      libusb_config_descriptor* cfg = nullptr;
      if (read_serial && libusb_get_active_config_descriptor(d, &cfg) != 0) {
        cfg = nullptr;
        if (libusb_get_config_descriptor(d, 0, &cfg) != 0) cfg = nullptr;  // unconfigured
      }
      if (cfg != nullptr) {
        for (int i = 0; i < cfg->bNumInterfaces && !info.uvc_streaming; ++i)
          for (int a = 0; a < cfg->interface[i].num_altsetting; ++a) {
            const libusb_interface_descriptor& alt = cfg->interface[i].altsetting[a];
            if (alt.bInterfaceClass == LIBUSB_CLASS_VIDEO && alt.bInterfaceSubClass == 0x02) info.uvc_streaming = true;
          }
        libusb_free_config_descriptor(cfg);
      }
    }
    info.bus = libusb_get_bus_number(d);
    info.address = libusb_get_device_address(d);
    return info;
  }

  static int LIBUSB_CALL OnHotplug(libusb_context*, libusb_device* d, libusb_hotplug_event event, void* self) {
    auto* t = static_cast<LibusbTransport*>(self);
    UsbHotplugEvent e;
    e.arrived = event == LIBUSB_HOTPLUG_EVENT_DEVICE_ARRIVED;
    e.device = Describe(d, /*read_serial=*/false);  // no control transfers inside the callback
    std::lock_guard lock(t->mu_);
    t->events_.push_back(e);
    return 0;
  }

  libusb_context* ctx_ = nullptr;
  libusb_device_handle* handle_ = nullptr;
  std::string name_;
  int claimed_ = -1;  // the claimed interface
  libusb_hotplug_callback_handle hotplug_ = 0;
  bool hotplug_registered_ = false;
  UsbStreamConfig config_;
  std::vector<uint8_t> buffer_;  // bulk
  // Isochronous stream state; touched only on the thread that handles this context's events.
  bool streaming_ = false, stopping_ = false, no_device_ = false;
  int in_flight_ = 0;
  std::vector<libusb_transfer*> transfers_;
  std::vector<std::vector<uint8_t>> buffers_, leaked_buffers_;
  std::deque<UsbTransfer> ready_;
  size_t max_ready_ = 16;
  std::mutex mu_;
  std::vector<UsbHotplugEvent> events_;
};

}  // namespace

Result<std::unique_ptr<UsbTransport>> MakeLibusbTransport() {
  auto t = std::make_unique<LibusbTransport>();
  HOLOCAP_RETURN_IF_ERROR(t->Init());
  return std::unique_ptr<UsbTransport>(std::move(t));
}

}  // namespace holocap::capture
