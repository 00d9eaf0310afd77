// UsbTransport over libusb 1.0 (synchronous bulk reads; hotplug callbacks where supported).
#include <fmt/format.h>
#include <libusb.h>

#include <mutex>

#include "capture/source/usb_transport.h"

namespace holocap::capture {
namespace {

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
        status = UnavailableError(fmt::format("libusb_open {:04x}:{:04x}: {} (permissions? udev rule?)", want.vid,
                                              want.pid, libusb_error_name(r)));
        break;
      }
      libusb_set_auto_detach_kernel_driver(handle_, 1);
      const int c = libusb_claim_interface(handle_, 0);
      if (c != 0) {
        status = UnavailableError(fmt::format("claiming interface 0 of {:04x}:{:04x}: {}", want.vid, want.pid,
                                              libusb_error_name(c)));
        libusb_close(handle_);
        handle_ = nullptr;
        break;
      }
      status = OkStatus();
      break;
    }
    if (list != nullptr) libusb_free_device_list(list, 1);
    return status;
  }

  void Close() override {
    if (handle_ == nullptr) return;
    libusb_release_interface(handle_, 0);
    libusb_close(handle_);
    handle_ = nullptr;
  }

  Status Reset() override {
    if (handle_ == nullptr) return NotFoundError("USB reset: no device open");
    const int r = libusb_reset_device(handle_);
    if (r == LIBUSB_ERROR_NOT_FOUND) return NotFoundError("USB reset: the device re-enumerated; reopen it");
    if (r != 0) return DeviceError(fmt::format("USB reset failed: {}", libusb_error_name(r)));
    return OkStatus();
  }

  Status StartStream(uint8_t endpoint, size_t max_payload) override {
    endpoint_ = endpoint;
    buffer_.resize(max_payload);
    return handle_ != nullptr ? OkStatus() : NotFoundError("USB stream: no device open");
  }

  UsbTransfer Next(std::chrono::milliseconds timeout) override {
    UsbTransfer t;
    if (handle_ == nullptr) {
      t.result = UsbTransfer::Result::kNoDevice;
      return t;
    }
    timeval zero{0, 0};
    libusb_handle_events_timeout_completed(ctx_, &zero, nullptr);  // deliver hotplug callbacks
    int got = 0;
    const int r = libusb_bulk_transfer(handle_, endpoint_, buffer_.data(), static_cast<int>(buffer_.size()), &got,
                                       static_cast<unsigned>(timeout.count()));
    if (r == LIBUSB_ERROR_TIMEOUT && got == 0) t.result = UsbTransfer::Result::kTimedOut;
    else if (r == LIBUSB_ERROR_NO_DEVICE) t.result = UsbTransfer::Result::kNoDevice;
    else if (r != 0 && r != LIBUSB_ERROR_TIMEOUT) t.result = UsbTransfer::Result::kError;
    else t.data.assign(buffer_.begin(), buffer_.begin() + got);
    return t;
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
  static UsbDeviceInfo Describe(libusb_device* d, bool read_serial) {
    UsbDeviceInfo info;
    libusb_device_descriptor desc{};
    if (libusb_get_device_descriptor(d, &desc) == 0) {
      info.vid = desc.idVendor;
      info.pid = desc.idProduct;
      libusb_device_handle* h = nullptr;
      if (read_serial && desc.iSerialNumber != 0 && libusb_open(d, &h) == 0) {
        unsigned char buf[256];
        const int n = libusb_get_string_descriptor_ascii(h, desc.iSerialNumber, buf, sizeof buf);
        if (n > 0) info.serial.assign(reinterpret_cast<char*>(buf), static_cast<size_t>(n));
        libusb_close(h);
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
  libusb_hotplug_callback_handle hotplug_ = 0;
  bool hotplug_registered_ = false;
  uint8_t endpoint_ = 0x81;
  std::vector<uint8_t> buffer_;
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
