// The capture devices this machine sees, each with the `source:` URI that opens it (rig.yaml,
// docs/formats.md): Aravis cameras (GigE / USB3 Vision, and the Fake interface when enabled)
// and USB devices, with whether they have a UVC VideoStreaming interface. For
// `holocap devices --cameras`; the command only prints it.
#pragma once

#include <string>
#include <vector>

#include "capture/source/usb_transport.h"

namespace holocap::capture {

struct CaptureDeviceInfo {
  std::string kind;  // "aravis" or "usb"
  std::string id;    // aravis: arv_get_device_id; usb: vid:pid
  std::string vendor, model, serial;
  std::string address;   // aravis: arv_get_device_address; usb: "bus B address A"
  std::string protocol;  // aravis: GigEVision, USB3Vision, Fake; usb: "UVC" or "USB"
  bool uvc = false;      // usb: has a VideoStreaming interface (class 0x0e, subclass 0x02)
  std::string uri;       // paste as the sensor's `source:` (usb: a depth stream's; add ?format=...)
};

struct DeviceListing {
  std::vector<CaptureDeviceInfo> devices;
  // Why a kind is missing: not built in, or its library could not start (libusb_init failed).
  std::vector<std::string> notes;
};

// arv_update_device_list() and every device Aravis lists; empty without Aravis (not built in).
std::vector<CaptureDeviceInfo> ListAravisCaptureDevices();
// The transport's Enumerate(), each device as a usb: URI (with its serial when it has one).
std::vector<CaptureDeviceInfo> ListUsbCaptureDevices(UsbTransport* transport);
// arv_enable_interface(`id`) ("Fake": Aravis' in-process fake camera, Aravis-Fake-GV01);
// false without Aravis.
bool EnableAravisInterface(const std::string& id);
// Both; USB through libusb (MakeLibusbTransport) when built in.
DeviceListing ListCaptureDevices();

}  // namespace holocap::capture
