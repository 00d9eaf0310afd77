#include "capture/source/device_listing.h"

#include <fmt/format.h>

#ifdef HOLOCAP_CAPTURE_ARAVIS
#include <arv.h>
#endif

namespace holocap::capture {
namespace {

std::string Str(const char* s) { return s == nullptr ? std::string() : std::string(s); }

// A serial goes into the URI's target: only when ':' '?' '&' '=' cannot confuse the parser.
bool UriSafe(const std::string& s) { return !s.empty() && s.find_first_of(":?&= ") == std::string::npos; }

}  // namespace

std::vector<CaptureDeviceInfo> ListAravisCaptureDevices() {
  std::vector<CaptureDeviceInfo> out;
#ifdef HOLOCAP_CAPTURE_ARAVIS
  arv_update_device_list();
  const unsigned n = arv_get_n_devices();
  for (unsigned i = 0; i < n; ++i) {
    CaptureDeviceInfo d;
    d.kind = "aravis";
    d.id = Str(arv_get_device_id(i));
    d.vendor = Str(arv_get_device_vendor(i));
    d.model = Str(arv_get_device_model(i));
    d.serial = Str(arv_get_device_serial_nbr(i));
    d.address = Str(arv_get_device_address(i));
    d.protocol = Str(arv_get_device_protocol(i));
    d.uri = "aravis:" + d.id;
    out.push_back(std::move(d));
  }
#endif
  return out;
}

bool EnableAravisInterface(const std::string& id) {
#ifdef HOLOCAP_CAPTURE_ARAVIS
  arv_enable_interface(id.c_str());
  return true;
#else
  (void)id;
  return false;
#endif
}

std::vector<CaptureDeviceInfo> ListUsbCaptureDevices(UsbTransport* transport) {
  std::vector<CaptureDeviceInfo> out;
  for (const UsbDeviceInfo& u : transport->Enumerate()) {
    CaptureDeviceInfo d;
    d.kind = "usb";
    d.id = fmt::format("{:04x}:{:04x}", u.vid, u.pid);
    d.model = u.product;
    d.serial = u.serial;
    d.address = fmt::format("bus {} address {}", u.bus, u.address);
    d.protocol = u.uvc_streaming ? "UVC" : "USB";
    d.uvc = u.uvc_streaming;
    d.uri = "usb:" + d.id + (UriSafe(u.serial) ? ":" + u.serial : "");
    out.push_back(std::move(d));
  }
  return out;
}

DeviceListing ListCaptureDevices() {
  DeviceListing l;
#ifdef HOLOCAP_CAPTURE_ARAVIS
  l.devices = ListAravisCaptureDevices();
#else
  l.notes.push_back("aravis: not built in (no aravis-0.8 at configure time)");
#endif
#ifdef HOLOCAP_CAPTURE_USB
  Result<std::unique_ptr<UsbTransport>> t = MakeLibusbTransport();
  if (t.ok()) {
    std::vector<CaptureDeviceInfo> usb = ListUsbCaptureDevices(t->get());
    l.devices.insert(l.devices.end(), std::make_move_iterator(usb.begin()), std::make_move_iterator(usb.end()));
  } else {
    l.notes.push_back("usb: " + t.status().message());
  }
#else
  l.notes.push_back("usb: not built in (no libusb-1.0 at configure time)");
#endif
  return l;
}

}  // namespace holocap::capture
