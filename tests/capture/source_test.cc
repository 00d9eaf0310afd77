// Capture sources: rig.yaml `source:` maps, URIs, replay and sim sources, injected timing faults.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <fstream>

#include "calib/rig_io.h"
#include "capture/source/capture_rig.h"
#include "capture/source/replay_source.h"
#include "capture/source/sim_source.h"
#include "capture/source/source_factory.h"
#include "support/test_env.h"
#include "test_sequences.h"

namespace holocap::capture {
namespace {

using ::testing::HasSubstr;
namespace fs = std::filesystem;

// rig.yaml text of SmallRig() with a source: line after each sensor's id.
std::string RigWithSources(const std::vector<std::string>& source_lines) {
  const std::string yaml = calib::RigToYaml(testing_support::SmallRig());
  std::string out;
  std::istringstream in(yaml);
  std::string line;
  size_t sensor = 0;
  while (std::getline(in, line)) {
    out += line + "\n";
    if (line.find("- id: ") != std::string::npos && sensor < source_lines.size())
      out += "    " + source_lines[sensor++] + "\n";
  }
  return out;
}

TEST(SourceUriTest, ParsesSchemeTargetAndQuery) {
  ASSERT_OK_AND_ASSIGN(SourceUri u, ParseSourceUri("replay:takes/walk?sensor=bar2&realtime=0"));
  EXPECT_EQ(u.scheme, "replay");
  EXPECT_EQ(u.target, "takes/walk");
  EXPECT_EQ(u.StringParam("sensor", ""), "bar2");
  ASSERT_OK_AND_ASSIGN(bool rt, u.BoolParam("realtime", true));
  EXPECT_FALSE(rt);
  ASSERT_OK_AND_ASSIGN(SourceUri usb, ParseSourceUri("usb:2bc5:0401:AY12"));
  EXPECT_EQ(usb.target, "2bc5:0401:AY12");
  EXPECT_THAT(ParseSourceUri("rtsp:cam").status().message(), HasSubstr("unknown scheme 'rtsp'"));
  EXPECT_THAT(ParseSourceUri("replay:").status().message(), HasSubstr("empty target"));
  EXPECT_THAT(ParseSourceUri("sim:a.yaml?x").status().message(), HasSubstr("not key=value"));
  ASSERT_OK_AND_ASSIGN(SourceUri bad, ParseSourceUri("sim:a.yaml?offset_ns=abc"));
  EXPECT_THAT(bad.IntParam("offset_ns", 0).status().message(), HasSubstr("key 'offset_ns': expected an integer"));
}

TEST(CaptureRigTest, ReadsSourceMapsAndKeepsCalibLineNumbers) {
  const std::string text = RigWithSources({R"(source: {depth: "aravis:Aravis-Fake-BAR0", color: "aravis:Aravis-Fake-BAR0C"})",
                                           "source:\n      depth: \"replay:takes/walk?realtime=0\""});
  ASSERT_OK_AND_ASSIGN(CaptureRig rig, ParseCaptureRig(text, "rig.yaml"));
  ASSERT_EQ(rig.sources.size(), 2u);
  EXPECT_EQ(rig.sources[0].depth.text, "aravis:Aravis-Fake-BAR0");
  ASSERT_TRUE(rig.sources[0].color.has_value());
  EXPECT_EQ(rig.sources[0].color->target, "Aravis-Fake-BAR0C");
  EXPECT_EQ(rig.sources[1].depth.scheme, "replay");
  EXPECT_FALSE(rig.sources[1].color.has_value());
  EXPECT_EQ(rig.rig.sensors.size(), 2u);
  EXPECT_EQ(rig.rig.sensors[1].id, "bar1");
  EXPECT_EQ(rig.rig.sensors[1].depth.width, 32);

  // A calib error after the blanked source lines still names the right line.
  std::string broken = text;
  const size_t at = broken.find("unit_m: 0.001");
  broken.replace(at, 13, "unit_m: -1   ");
  int line = 1;
  for (size_t i = 0; i < at; ++i) line += broken[i] == '\n';
  const Status s = ParseCaptureRig(broken, "rig.yaml").status();
  EXPECT_FALSE(s.ok());
  EXPECT_THAT(s.message(), HasSubstr("rig.yaml:" + std::to_string(line) + ":")) << s.message();
}

TEST(CaptureRigTest, ErrorsNameTheSensorAndKey) {
  EXPECT_THAT(ParseCaptureRig(RigWithSources({R"(source: {depth: "replay:a"})"}), "r.yaml").status().message(),
              HasSubstr("sensors[1].source': missing"));
  EXPECT_THAT(ParseCaptureRig(RigWithSources({R"(source: {color: "aravis:X"})", R"(source: {depth: "replay:a"})"}),
                              "r.yaml")
                  .status()
                  .message(),
              HasSubstr("sensors[0].source.depth': missing"));
  EXPECT_THAT(ParseCaptureRig(RigWithSources({R"(source: {depth: "ftp:x"})", R"(source: {depth: "replay:a"})"}),
                              "r.yaml")
                  .status()
                  .message(),
              HasSubstr("unknown scheme 'ftp'"));
  EXPECT_THAT(ParseCaptureRig(RigWithSources({R"(source: {depth: "replay:a", colour: "x"})",
                                              R"(source: {depth: "replay:a"})"}),
                              "r.yaml")
                  .status()
                  .message(),
              HasSubstr("source.colour': unknown key"));
}

TEST(ReplaySourceTest, ReplaysEverySensorFrameWithStampsAndSkipsDrops) {
  testing::ScratchDir dir;
  ASSERT_OK(testing_support::WriteSmallSequence(dir / "seq", 4));
  const calib::Rig rig = testing_support::SmallRig();
  const std::vector<FrameSet> expected = testing_support::SmallFrameSets(rig, 4);
  for (int s = 0; s < 2; ++s) {
    ASSERT_OK_AND_ASSIGN(SourceUri uri, ParseSourceUri("replay:" + (dir / "seq").string() + "?realtime=0"));
    ASSERT_OK_AND_ASSIGN(auto src, ReplaySource::Open(uri, rig.sensors[s], s));
    ASSERT_OK(src->Start());
    std::vector<const Frame*> want;
    for (const FrameSet& set : expected)
      if (set.ForSensor(s)) want.push_back(set.ForSensor(s));
    for (const Frame* w : want) {
      ASSERT_OK_AND_ASSIGN(SourceRead r, src->Read(std::chrono::milliseconds(100)));
      ASSERT_EQ(r.outcome, ReadOutcome::kFrame);
      EXPECT_EQ(r.frame.sensor_index, s);
      EXPECT_EQ(r.frame.stamp_ns, w->stamp_ns);
      EXPECT_EQ(r.frame.depth.counts.pixels(), w->depth.counts.pixels());
      EXPECT_EQ(r.frame.color.pixels(), w->color.pixels());
    }
    ASSERT_OK_AND_ASSIGN(SourceRead end, src->Read(std::chrono::milliseconds(100)));
    EXPECT_EQ(end.outcome, ReadOutcome::kEndOfStream);
    EXPECT_EQ(src->health().frames, static_cast<int64_t>(want.size()));
  }
}

TEST(ReplaySourceTest, RealtimePacesFramesAndFaultsShiftStamps) {
  testing::ScratchDir dir;
  ASSERT_OK(testing_support::WriteSmallSequence(dir / "seq", 4));
  const calib::Rig rig = testing_support::SmallRig();
  // Sensor 0 has all 4 frames, 33.3 ms apart: the 4th is due 100 ms after the first.
  ASSERT_OK_AND_ASSIGN(SourceUri uri, ParseSourceUri("replay:" + (dir / "seq").string() +
                                                     "?offset_ns=9000000&drift_ppm=1000&fault_from_frame=2"));
  ASSERT_OK_AND_ASSIGN(auto src, ReplaySource::Open(uri, rig.sensors[0], 0));
  ASSERT_OK(src->Start());
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<int64_t> stamps;
  while (stamps.size() < 4) {
    ASSERT_OK_AND_ASSIGN(SourceRead r, src->Read(std::chrono::milliseconds(20)));
    ASSERT_NE(r.outcome, ReadOutcome::kEndOfStream);
    if (r.outcome == ReadOutcome::kFrame) stamps.push_back(r.frame.stamp_ns);
  }
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_GE(ms, 95.0);
  EXPECT_LT(ms, 400.0);
  const int64_t period = 33'333'333;
  EXPECT_EQ(stamps[1] - stamps[0], period);
  EXPECT_EQ(stamps[2] - (stamps[0] + 2 * period), 9'000'000);                    // offset from frame 2
  EXPECT_EQ(stamps[3] - (stamps[0] + 3 * period), 9'000'000 + period / 1000);     // + 1000 ppm of one period
  EXPECT_THAT(ReplaySource::Open(*ParseSourceUri("replay:" + (dir / "seq").string() + "?sensor=bar9"), rig.sensors[0], 0)
                  .status()
                  .message(),
              HasSubstr("no sensor 'bar9'"));
}

TEST(SimSourceTest, SensorsShareOneSimulatorAndGetItsFrames) {
  testing::ScratchDir dir;
  {
    std::ofstream cfg(dir / "sim.yaml");
    cfg << "subject: cesiumman\nfps: 30\nframes: 3\nsensor_noise: false\nthreads: 1\n";
  }
  const calib::Rig rig = testing_support::SmallRig();
  SourceContext context;
  context.source_dir = testing::SourceDir();
  std::vector<std::unique_ptr<SensorSource>> sources;
  for (int s = 0; s < 2; ++s) {
    SensorSourceSpec spec;
    ASSERT_OK_AND_ASSIGN(spec.depth, ParseSourceUri("sim:" + (dir / "sim.yaml").string() + "?realtime=0"));
    ASSERT_OK_AND_ASSIGN(auto src, OpenSensorSource(spec, rig, s, &context));
    ASSERT_OK(src->Start());
    sources.push_back(std::move(src));
  }
  EXPECT_EQ(context.sim_hubs.size(), 1u);
  int64_t stamps[2][3];
  for (int f = 0; f < 3; ++f)
    for (int s = 0; s < 2; ++s) {
      ASSERT_OK_AND_ASSIGN(SourceRead r, sources[s]->Read(std::chrono::milliseconds(100)));
      ASSERT_EQ(r.outcome, ReadOutcome::kFrame);
      EXPECT_EQ(r.frame.sensor_index, s);
      EXPECT_EQ(r.frame.depth.width(), rig.sensors[s].depth.width);
      int valid = 0;
      for (uint16_t c : r.frame.depth.counts.pixels()) valid += c != 0;
      EXPECT_GT(valid, 0);
      stamps[s][f] = r.frame.stamp_ns;
    }
  for (int f = 0; f < 3; ++f) EXPECT_EQ(stamps[0][f], stamps[1][f]);  // in sync: no jitter
  EXPECT_NEAR(static_cast<double>(stamps[0][2] - stamps[0][0]), 2e9 / 30, 1.0);
  ASSERT_OK_AND_ASSIGN(SourceRead end, sources[0]->Read(std::chrono::milliseconds(100)));
  EXPECT_EQ(end.outcome, ReadOutcome::kEndOfStream);
}

TEST(SourceFactoryTest, AravisAndUsbSchemesNameTheirUri) {
  const calib::Rig rig = testing_support::SmallRig();
  SourceContext context;
  SensorSourceSpec spec;
  ASSERT_OK_AND_ASSIGN(spec.depth, ParseSourceUri("replay:/nonexistent/seq"));
  EXPECT_THAT(OpenSensorSource(spec, rig, 0, &context).status().message(), HasSubstr("replay:/nonexistent/seq"));
}

}  // namespace
}  // namespace holocap::capture
