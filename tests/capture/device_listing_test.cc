// The capture-device listing (device_listing.h): USB devices from a scripted transport's
// Enumerate() as usb: URIs that open through UsbSource, and Aravis' in-process fake camera
// (arv_enable_interface("Fake")) listed with the aravis: URI that opens and streams through the
// source factory; and `holocap devices --cameras [--json]` printing the same listing.
#include <gmock/gmock.h>
#include <gtest/gtest.h>


#include <algorithm>
#include <cstdlib>
#include <nlohmann/json.hpp>
#include <set>

#include "capture/source/device_listing.h"
#include "capture/source/source_factory.h"
#include "capture/source/usb_source.h"
#include "scripted_usb_transport.h"
#include "support/test_env.h"

namespace holocap::capture {
namespace {

using Ms = std::chrono::milliseconds;

calib::Sensor Sensor(int w, int h) {
  calib::Sensor s;
  s.id = "bar0";
  s.depth = CameraModel::Pinhole(w, h, 60, 60, (w - 1) / 2.0, (h - 1) / 2.0);
  s.color = s.depth;
  return s;
}

TEST(DeviceListingTest, UsbDevicesAreListedWithAUriThatOpens) {
  auto script = std::make_shared<UsbScript>();
  ScriptedUsbTransport lister(script);
  const std::vector<CaptureDeviceInfo> devices = ListUsbCaptureDevices(&lister);
  ASSERT_EQ(devices.size(), 2u);
  EXPECT_EQ(devices[0].uri, "usb:1234:0001:OTHER");
  EXPECT_FALSE(devices[0].uvc);
  EXPECT_EQ(devices[0].protocol, "USB");
  const CaptureDeviceInfo& cam = devices[1];
  EXPECT_EQ(cam.kind, "usb");
  EXPECT_EQ(cam.id, "2bc5:0401");
  EXPECT_EQ(cam.serial, "AY42");
  EXPECT_EQ(cam.model, "Depth Bar");
  EXPECT_EQ(cam.address, "bus 1 address 7");
  EXPECT_TRUE(cam.uvc);
  EXPECT_EQ(cam.protocol, "UVC");
  EXPECT_EQ(cam.uri, "usb:2bc5:0401:AY42");
  // That URI (plus the stream's endpoint) opens the device it names.
  auto uri = ParseSourceUri(cam.uri + "?endpoint=130");
  ASSERT_TRUE(uri.ok());
  auto src = UsbSource::Open(*uri, Sensor(8, 6), 0, std::make_unique<ScriptedUsbTransport>(script));
  ASSERT_TRUE(src.ok()) << src.status().message();
  ASSERT_TRUE((*src)->Start().ok());
  EXPECT_EQ(script->opens, 1);
}

TEST(DeviceListingTest, TheCliPrintsTheSameListingAsTextAndJson) {
  auto run = [](const std::string& args) {
    const testing::CommandRun r = testing::RunHolocap("devices " + args);
    EXPECT_EQ(r.exit_code, 0) << args << ": " << r.err;
    return r.out;
  };
  const DeviceListing here = ListCaptureDevices();
  std::set<std::string> want;
  for (const CaptureDeviceInfo& d : here.devices)
    if (d.protocol != "Fake") want.insert(d.uri);  // this process may have the Fake interface enabled
  const nlohmann::json j = nlohmann::json::parse(run("--cameras --json"));
  ASSERT_TRUE(j.contains("opencl") && j.contains("cameras") && j.contains("notes")) << j.dump();
  std::set<std::string> got;
  for (const auto& c : j["cameras"]) {
    const std::string uri = c["uri"], kind = c["kind"];
    EXPECT_EQ(uri.rfind(kind + ":", 0), 0u) << uri;
    EXPECT_TRUE(ParseSourceUri(uri).ok()) << uri;
    got.insert(uri);
  }
  EXPECT_EQ(got, want);
  EXPECT_EQ(j["notes"].size(), here.notes.size());
  const std::string text = run("--cameras");
  EXPECT_NE(text.find("capture devices:"), std::string::npos) << text;
  for (const std::string& uri : want) EXPECT_NE(text.find("source: " + uri), std::string::npos) << uri;
  // Without --cameras the OpenCL listing alone, as before.
  EXPECT_EQ(run("").find("capture devices:"), std::string::npos);
}

#ifdef HOLOCAP_TEST_ARAVIS  // tests/capture/CMakeLists.txt: Aravis 0.8 was found
TEST(DeviceListingTest, TheAravisFakeCameraIsListedAndItsUriStreams) {
  ASSERT_TRUE(EnableAravisInterface("Fake")) << "capture was built without Aravis but the test with it";
  const std::vector<CaptureDeviceInfo> devices = ListAravisCaptureDevices();
  auto it = std::find_if(devices.begin(), devices.end(), [](const CaptureDeviceInfo& d) { return d.protocol == "Fake"; });
  ASSERT_NE(it, devices.end()) << "the Fake interface lists no camera";
  EXPECT_EQ(it->kind, "aravis");
  EXPECT_EQ(it->uri, "aravis:" + it->id);
  EXPECT_FALSE(it->id.empty());
  // The exact URI through the source factory: opens, starts and delivers a frame.
  auto uri = ParseSourceUri(it->uri);
  ASSERT_TRUE(uri.ok()) << uri.status().message();
  calib::Rig rig;
  rig.sensors.push_back(Sensor(64, 48));
  SensorSourceSpec spec;
  spec.depth = *uri;
  SourceContext context;
  auto src = OpenSensorSource(spec, rig, 0, &context);
  ASSERT_TRUE(src.ok()) << src.status().message();
  ASSERT_TRUE((*src)->Start().ok());
  bool got = false;
  for (int i = 0; i < 20 && !got; ++i) {
    auto r = (*src)->Read(Ms(200));
    ASSERT_TRUE(r.ok()) << r.status().message();
    if (r->outcome == ReadOutcome::kFrame) {
      got = true;
      EXPECT_EQ(r->frame.depth.width(), 64);
      EXPECT_EQ(r->frame.depth.height(), 48);
    }
  }
  (*src)->Stop();
  EXPECT_TRUE(got) << "no frame from " << it->uri << " in 4 s";
}
#endif

}  // namespace
}  // namespace holocap::capture
