// Live capture under the supervisor (issues #8 and #9): the frame set message (exact round trip,
// damaged input, the slot-size check), the capture stats message and its totals across restarts,
// the capture counters as Prometheus metrics, the serve config's capture: section, and
// `holocap supervise` with a capture worker replaying a simulated take: GET /metrics shows per-bar
// counters that grow and end at exactly the take's frames, and a kill -9 of the capture worker is
// restarted, replays again, and the counters and frame ids carry on from where they were.
#include <fcntl.h>
#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <chrono>
#include <fstream>
#include <optional>
#include <regex>
#include <thread>

#include "calib/rig_io.h"
#include "capture/test_sequences.h"
#include "server/gateway/capture_metrics.h"
#include "server/gateway/draco_mesh_codec.h"
#include "server/gateway/stream_header.h"
#include "server/gateway/gateway_metrics.h"
#include "server/ipc/capture_stats_message.h"
#include "server/ipc/frame_set_message.h"
#include "server/ipc/shm_ring.h"
#include "server/process/supervisor_config.h"
#include "server/server_test_support.h"
#include "support/test_env.h"


namespace holocap::server {
namespace {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using namespace std::chrono_literals;
using ::testing::HasSubstr;
namespace fs = std::filesystem;

constexpr char kToken[] = "capture-worker-test-token";

// ---------------------------------------------------------------------------------------------
// Frame set message

ipc::FrameSetMessage SampleMessage(const calib::Rig& rig) {
  ipc::FrameSetMessage m;
  m.frame_id = 0x0123456789abcdefull;
  m.capture_time_ns = 1'765'000'000'123'456'789ull;
  m.set.index = 41;
  m.set.rig_time_ns = -5;  // signed on purpose
  m.set.frames.push_back(capture::testing_support::RandomFrame(rig, 0, 7, /*with_mask=*/true));
  m.set.frames.push_back(capture::testing_support::RandomFrame(rig, 1, 7, /*with_mask=*/false));
  m.set.frames[1].depth.unit_m = 0.000125;
  m.missing = {3};
  m.excluded = {2, 5};
  return m;
}

TEST(FrameSetMessageTest, ExactRoundTripOfEveryPixelStampAndFlag) {
  const calib::Rig rig = capture::testing_support::SmallRig();
  const ipc::FrameSetMessage m = SampleMessage(rig);
  const std::string bytes = ipc::EncodeFrameSetMessage(m);
  EXPECT_EQ(bytes.size(), ipc::FrameSetMessageBytes(m));
  // header + 5 view records + (32×24×2 + 40×30×3 + 32×24) + (32×24×2 + 40×30×3)
  EXPECT_EQ(bytes.size(), 64u + 5 * 64 + (1536 + 3600 + 768) + (1536 + 3600));
  ASSERT_OK_AND_ASSIGN(const ipc::FrameSetMessage d, ipc::DecodeFrameSetMessage(bytes));
  EXPECT_EQ(d.frame_id, m.frame_id);
  EXPECT_EQ(d.capture_time_ns, m.capture_time_ns);
  EXPECT_EQ(d.set.index, m.set.index);
  EXPECT_EQ(d.set.rig_time_ns, m.set.rig_time_ns);
  EXPECT_EQ(d.missing, m.missing);
  EXPECT_EQ(d.excluded, m.excluded);
  ASSERT_EQ(d.set.frames.size(), m.set.frames.size());
  for (size_t i = 0; i < m.set.frames.size(); ++i) {
    const capture::Frame &a = m.set.frames[i], &b = d.set.frames[i];
    EXPECT_EQ(b.sensor_index, a.sensor_index);
    EXPECT_EQ(b.stamp_ns, a.stamp_ns);
    EXPECT_EQ(b.depth.unit_m, a.depth.unit_m);  // bit-exact double
    EXPECT_EQ(b.depth.width(), a.depth.width());
    EXPECT_EQ(b.depth.height(), a.depth.height());
    EXPECT_EQ(b.depth.counts.pixels(), a.depth.counts.pixels());
    EXPECT_EQ(b.color.width(), a.color.width());
    EXPECT_EQ(b.color.pixels(), a.color.pixels());
    EXPECT_EQ(b.mask.width(), a.mask.width());
    EXPECT_EQ(b.mask.pixels(), a.mask.pixels());
  }
  // Re-encoding the decoded message gives the same bytes.
  EXPECT_EQ(ipc::EncodeFrameSetMessage(d), bytes);
  // A full set of this rig never exceeds the rig's maximum (the frame ring's automatic slot size).
  ipc::FrameSetMessage full;
  for (int s = 0; s < 2; ++s) full.set.frames.push_back(capture::testing_support::RandomFrame(rig, s, 1, true));
  EXPECT_EQ(ipc::FrameSetMessageBytes(full), ipc::MaxFrameSetMessageBytes(rig));
}

TEST(FrameSetMessageTest, DamagedMessagesAreDataLossNamingTheField) {
  const calib::Rig rig = capture::testing_support::SmallRig();
  const std::string bytes = ipc::EncodeFrameSetMessage(SampleMessage(rig));
  auto error = [](std::string_view b) { return ipc::DecodeFrameSetMessage(b).status(); };
  EXPECT_EQ(error(bytes.substr(0, 10)).code(), StatusCode::kDataLoss);
  EXPECT_THAT(error(bytes.substr(0, 10)).message(), HasSubstr("shorter than the 64 byte header"));
  // Every truncation point fails, none crashes or reads past the end (ASan).
  for (size_t n = 0; n < bytes.size(); n += 97) EXPECT_FALSE(ipc::DecodeFrameSetMessage(bytes.substr(0, n)).ok()) << n;
  EXPECT_THAT(error(bytes + "x").message(), HasSubstr("views end at byte"));
  std::string magic = bytes;
  magic[0] = 'X';
  EXPECT_THAT(error(magic).message(), HasSubstr("magic"));
  std::string version = bytes;
  version[4] = 9;
  EXPECT_THAT(error(version).message(), HasSubstr("version 9"));
  std::string flags = bytes;
  flags[64 + 4] = 8;  // the first view's flags
  EXPECT_THAT(error(flags).message(), HasSubstr("view 0 has flags 8"));
  std::string width = bytes;
  width[64 + 16] = static_cast<char>(0xff);  // the first view's depth width: 255 instead of 32
  EXPECT_THAT(error(width).message(), HasSubstr("view 0 needs"));
}

TEST(FrameSetMessageTest, AMessageLargerThanTheSlotIsRefusedNamingBothSizes) {
  const std::string name = fmt::format("holocap-test-frameslot-{}", getpid());
  const calib::Rig rig = capture::testing_support::SmallRig();
  const std::string bytes = ipc::EncodeFrameSetMessage(SampleMessage(rig));
  ASSERT_OK_AND_ASSIGN(ipc::ShmRing ring, ipc::ShmRing::Create(name, {.slot_bytes = 4096, .slot_count = 2}));
  ASSERT_OK_AND_ASSIGN(ipc::ShmRingProducer producer, ipc::ShmRingProducer::Attach(name));
  const Status s = producer.Write(bytes);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr(std::to_string(bytes.size())));
  EXPECT_THAT(s.message(), HasSubstr("4096"));
  ipc::ShmRing::Remove(name);
}

// ---------------------------------------------------------------------------------------------
// Capture stats message and metrics

ipc::CaptureStatsMessage SampleStats() {
  ipc::CaptureStatsMessage m;
  m.sets = 120;
  m.published = 118;
  m.generation = 2;
  m.monotonic_ns = 987654321;
  for (int b = 0; b < 2; ++b) {
    capture::BarLiveStats s;
    s.id = "bar" + std::to_string(b);
    s.fps = 29.5 + b;
    s.frames = 119 + b;
    s.missing = 1 - b;
    s.excluded = 3 * b;
    s.offset_ns = b ? -2'500'000 : 125'000;
    s.state = b ? capture::BarState::kOutOfSync : capture::BarState::kOk;
    s.health.frames = 119 + b;
    s.health.incomplete = 4;
    s.health.disconnects = b;
    s.health.reconnects = b;
    s.health.connected = b == 0;
    s.health.counters = {{"n_resend_requests", 17 + b}, {"n_missing_packets", 5}};
    m.bars.push_back(s);
  }
  return m;
}

void ExpectSameBars(const std::vector<capture::BarLiveStats>& a, const std::vector<capture::BarLiveStats>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].id, b[i].id);
    EXPECT_EQ(a[i].fps, b[i].fps);
    EXPECT_EQ(a[i].frames, b[i].frames);
    EXPECT_EQ(a[i].missing, b[i].missing);
    EXPECT_EQ(a[i].excluded, b[i].excluded);
    EXPECT_EQ(a[i].offset_ns, b[i].offset_ns);
    EXPECT_EQ(a[i].state, b[i].state);
    EXPECT_EQ(a[i].health.frames, b[i].health.frames);
    EXPECT_EQ(a[i].health.incomplete, b[i].health.incomplete);
    EXPECT_EQ(a[i].health.disconnects, b[i].health.disconnects);
    EXPECT_EQ(a[i].health.reconnects, b[i].health.reconnects);
    EXPECT_EQ(a[i].health.connected, b[i].health.connected);
    EXPECT_EQ(a[i].health.counters, b[i].health.counters);
  }
}

TEST(CaptureStatsMessageTest, ExactRoundTripDamageAndTotalsAcrossARestart) {
  const ipc::CaptureStatsMessage m = SampleStats();
  const std::string bytes = ipc::EncodeCaptureStatsMessage(m);
  ASSERT_OK_AND_ASSIGN(const ipc::CaptureStatsMessage d, ipc::DecodeCaptureStatsMessage(bytes));
  EXPECT_EQ(d.sets, m.sets);
  EXPECT_EQ(d.published, m.published);
  EXPECT_EQ(d.generation, m.generation);
  EXPECT_EQ(d.monotonic_ns, m.monotonic_ns);
  ExpectSameBars(d.bars, m.bars);
  EXPECT_EQ(ipc::EncodeCaptureStatsMessage(d), bytes);
  for (size_t n = 0; n < bytes.size(); ++n)
    EXPECT_EQ(ipc::DecodeCaptureStatsMessage(bytes.substr(0, n)).status().code(), StatusCode::kDataLoss) << n;
  EXPECT_THAT(ipc::DecodeCaptureStatsMessage(bytes + "zz").status().message(), HasSubstr("2 trailing bytes"));

  // A restarted worker's fresh counters plus the last message of the one before.
  ipc::CaptureStatsMessage fresh = SampleStats();
  fresh.sets = 10;
  fresh.published = 9;
  fresh.bars[0].frames = 10;
  fresh.bars[0].health.counters = {{"n_resend_requests", 1}, {"n_new", 2}};
  fresh.bars[1].id = "bar7";  // not in the base: unchanged
  const ipc::CaptureStatsMessage sum = ipc::AddCaptureTotals(m, fresh);
  EXPECT_EQ(sum.sets, 130u);
  EXPECT_EQ(sum.published, 127u);
  EXPECT_EQ(sum.bars[0].frames, 129);
  EXPECT_EQ(sum.bars[0].missing, 2);
  EXPECT_EQ(sum.bars[0].health.incomplete, 8);
  EXPECT_EQ(sum.bars[0].health.counters.at("n_resend_requests"), 18);
  EXPECT_EQ(sum.bars[0].health.counters.at("n_missing_packets"), 5);
  EXPECT_EQ(sum.bars[0].health.counters.at("n_new"), 2);
  EXPECT_EQ(sum.bars[0].fps, fresh.bars[0].fps);  // rates and states are the current worker's
  EXPECT_EQ(sum.bars[1].frames, fresh.bars[1].frames);
}

// The value of the sample `name{labels}` in Prometheus text, or nullopt.
std::optional<double> Sample(const std::string& text, const std::string& series) {
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line))
    if (line.rfind(series + " ", 0) == 0) return std::stod(line.substr(series.size() + 1));
  return std::nullopt;
}

TEST(CaptureMetricsTest, PerBarSeriesThroughGatewayMetricsAndCountersNeverGoDown) {
  auto metrics = std::make_shared<CaptureMetrics>();
  metrics->Update(SampleStats(), 987654321 + 250'000'000);
  const std::string text = metrics->Serialize();
  EXPECT_EQ(Sample(text, R"(holocap_capture_frames_total{bar="bar0"})"), 119);
  EXPECT_EQ(Sample(text, R"(holocap_capture_frames_total{bar="bar1"})"), 120);
  EXPECT_EQ(Sample(text, R"(holocap_capture_missing_total{bar="bar0"})"), 1);
  EXPECT_EQ(Sample(text, R"(holocap_capture_excluded_total{bar="bar1"})"), 3);
  EXPECT_EQ(Sample(text, R"(holocap_capture_fps{bar="bar1"})"), 30.5);
  EXPECT_EQ(Sample(text, R"(holocap_capture_sync_offset_seconds{bar="bar1"})"), -0.0025);
  EXPECT_EQ(Sample(text, R"(holocap_capture_bar_up{bar="bar0"})"), 1);
  EXPECT_EQ(Sample(text, R"(holocap_capture_bar_up{bar="bar1"})"), 0);
  EXPECT_EQ(Sample(text, R"(holocap_capture_bar_state{bar="bar1",state="out-of-sync"})"), 1)
      << text;
  EXPECT_EQ(Sample(text, R"(holocap_capture_source_events_total{bar="bar1",counter="n_resend_requests"})"), 18);
  EXPECT_EQ(Sample(text, R"(holocap_capture_source_connected{bar="bar1"})"), 0);
  EXPECT_EQ(Sample(text, "holocap_capture_sets_total"), 120);
  EXPECT_EQ(Sample(text, "holocap_capture_published_total"), 118);
  EXPECT_EQ(Sample(text, "holocap_capture_stats_age_seconds"), 0.25);
  EXPECT_EQ(Sample(text, "holocap_capture_worker_generation"), 2);

  // Counters follow the totals up and never down (a stale message cannot lower them).
  ipc::CaptureStatsMessage next = SampleStats();
  next.bars[0].frames = 150;
  next.bars[1].frames = 100;
  metrics->Update(next, 0);
  const std::string later = metrics->Serialize();
  EXPECT_EQ(Sample(later, R"(holocap_capture_frames_total{bar="bar0"})"), 150);
  EXPECT_EQ(Sample(later, R"(holocap_capture_frames_total{bar="bar1"})"), 120);

  // GatewayMetrics serves them after its own once registered, and stops when they are gone.
  GatewayMetrics gateway;
  EXPECT_FALSE(Sample(gateway.Serialize(), R"(holocap_capture_frames_total{bar="bar0"})"));
  gateway.AddCollectable(metrics->registry());
  const std::string served = gateway.Serialize();
  EXPECT_EQ(Sample(served, R"(holocap_capture_frames_total{bar="bar0"})"), 150);
  EXPECT_EQ(Sample(served, "holocap_stream_frames_in_total"), 0);
  metrics.reset();
  EXPECT_FALSE(Sample(gateway.Serialize(), R"(holocap_capture_frames_total{bar="bar0"})"));
}

TEST(SupervisorConfigTest, CaptureSectionErrorsNameFileLineAndKey) {
  holocap::testing::ScratchDir dir("holocap-capture-config");
  auto load = [&](const std::string& text) {
    holocap::testing::WriteFile(dir / "serve.yaml", text);
    return LoadSupervisorConfig((dir / "serve.yaml").string());
  };
  ASSERT_OK_AND_ASSIGN(const SupervisorConfig none, load("format: holocap-serve\n"));
  EXPECT_FALSE(none.capture_enabled());
  ASSERT_OK_AND_ASSIGN(const SupervisorConfig on,
                       load("format: holocap-serve\ncapture:\n  rig: r.yaml\n  frame_slots: 6\n"));
  EXPECT_TRUE(on.capture_enabled());
  EXPECT_EQ(on.capture_rig, "r.yaml");
  EXPECT_EQ(on.frame_slots, 6u);
  EXPECT_EQ(on.frame_slot_bytes, 0u);
  const Status typo = load("format: holocap-serve\ncapture:\n  rig: r.yaml\n  slots: 6\n").status();
  EXPECT_EQ(typo.code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(typo.message(), HasSubstr("serve.yaml:4:"));
  EXPECT_THAT(typo.message(), HasSubstr("capture.slots"));
  EXPECT_THAT(typo.message(), HasSubstr("frame_slots"));  // the list of expected keys
  const Status range = load("capture: {rig: r.yaml, frame_slots: 1}\n").status();
  EXPECT_THAT(range.message(), HasSubstr("capture.frame_slots"));
  EXPECT_THAT(range.message(), HasSubstr("2 to 4096"));
  const Status bytes = load("capture: {rig: r.yaml, frame_slot_bytes: 10}\n").status();
  EXPECT_THAT(bytes.message(), HasSubstr("0 sizes the slot from the rig"));
  const Status fps = load("capture: {rig: r.yaml, fps: 0}\n").status();
  EXPECT_THAT(fps.message(), HasSubstr("capture.fps"));
}

// ---------------------------------------------------------------------------------------------
// The supervised capture worker

using test_support::FreePort;
using test_support::HttpGet;
using test_support::SupervisorProcess;

// A simulated take of the small studio, and a capture rig of its first `bars` sensors, each
// replaying its own sensor of the take in real time (`query` appended to each URI).
struct Take {
  fs::path seq, rig;
  int frames = 0;
};

Take SimulateTake(const fs::path& dir, int frames, int bars, const std::string& query) {
  Take t{dir / "seq", dir / "capture-rig.yaml", frames};
  // The first `bars` sensors of the small studio (the simulator renders only those).
  Result<calib::Rig> rig = calib::LoadRig((holocap::testing::SourceDir() / "configs/rig/studio8-small.yaml").string());
  EXPECT_TRUE(rig.ok()) << rig.status().ToString();
  if (!rig.ok()) return t;
  rig->sensors.resize(static_cast<size_t>(bars));
  EXPECT_OK(calib::SaveRig(*rig, (dir / "sim-rig.yaml").string()));
  const std::string bin = (holocap::testing::BinaryDir() / "bin/holocap").string();
  const std::string simulate = bin + " -q simulate --rig " + (dir / "sim-rig.yaml").string() +
                               " --subject cesiumman --frames " + std::to_string(frames) + " --out " + t.seq.string();
  EXPECT_EQ(std::system(simulate.c_str()), 0) << simulate;
  std::ofstream out(t.rig);
  std::istringstream in(calib::RigToYaml(*rig));
  std::string line;
  while (std::getline(in, line)) {
    out << line << "\n";
    if (line.find("- id: ") != std::string::npos)
      out << "    source: {depth: \"replay:" << t.seq.string() << query << "\"}\n";
  }
  return t;
}

std::string CaptureConfig(const std::string& ring, uint16_t port, const fs::path& status_file, const Take& take) {
  return fmt::format(R"(format: holocap-serve
version: 1
ring: {{name: {}, slot_bytes: 1048576, slots: 4}}
reconstruct: {{fps: 30}}
capture: {{rig: {}, fps: 30, frame_slots: 4, stats_interval_ms: 100}}
gateway: {{port: {}, token: {}}}
supervisor:
  heartbeat_ms: 50
  heartbeat_timeout_ms: 1000
  start_timeout_ms: 15000
  min_uptime_ms: 200
  status_file: {}
  status_interval_ms: 100
)",
                     ring, take.rig.string(), port, kToken, status_file.string());
}

// The supervisor's health JSON's child `name`, or null.
nlohmann::json ChildStatus(const fs::path& status_file, const std::string& name) {
  const nlohmann::json j = nlohmann::json::parse(holocap::testing::ReadFile(status_file), nullptr, false);
  if (!j.is_object() || !j.contains("children")) return nullptr;
  for (const nlohmann::json& c : j["children"])
    if (c.value("name", "") == name) return c;
  return nullptr;
}

// Polls /metrics until `done` holds for the text (or `limit` passes); every frames_total{bar0}
// value seen on the way goes into *seen (in order).
bool PollMetrics(uint16_t port, std::chrono::milliseconds limit, const std::function<bool(const std::string&)>& done,
                 std::vector<double>* seen, std::string* last) {
  const auto deadline = std::chrono::steady_clock::now() + limit;
  while (std::chrono::steady_clock::now() < deadline) {
    *last = HttpGet(port, "/metrics");
    if (const std::optional<double> v = Sample(*last, R"(holocap_capture_frames_total{bar="bar0"})"))
      if (seen->empty() || seen->back() != *v) seen->push_back(*v);
    if (done(*last)) return true;
    std::this_thread::sleep_for(20ms);
  }
  return false;
}

// A take of 24 frames replayed once by 2 bars at 30 fps: /metrics counts up to exactly 24 frames per
// bar and 24 published sets; kill -9 of the capture worker: it is restarted (from its standby),
// replays the take again, and the counters go on to 48, frame ids to 47.
TEST(CaptureWorkerTest, MetricsCountTheCapturedFramesPerBarAndCarryOnAcrossKillNine) {
  holocap::testing::ScratchDir dir("holocap-capture-worker");
  constexpr int kFrames = 24, kBars = 2;
  const Take take = SimulateTake(dir.path(), kFrames, kBars, "");
  const std::string ring = fmt::format("holocap-test-capture-{}", getpid());
  const uint16_t port = FreePort();
  holocap::testing::WriteFile(dir / "serve.yaml", CaptureConfig(ring, port, dir / "status.json", take));
  SupervisorProcess sup(dir / "serve.yaml", dir.path());
  ASSERT_GT(sup.pid(), 0);

  // Every frame of the take is read and pushed (exact); one set per frame slot, each published.
  // (Whether a set has both views depends on the wall clock: a bar whose reader falls behind on a
  // loaded box counts `missing`, which is bounded by the sets.)
  auto frames_are = [](double n) {
    return [n](const std::string& text) {
      for (const char* bar : {"bar0", "bar1"}) {
        if (Sample(text, fmt::format(R"(holocap_capture_frames_total{{bar="{}"}})", bar)) != n) return false;
        if (Sample(text, fmt::format(R"(holocap_capture_missing_total{{bar="{}"}})", bar)).value_or(1e9) > n) return false;
      }
      return Sample(text, "holocap_capture_sets_total") == n && Sample(text, "holocap_capture_published_total") == n;
    };
  };
  std::vector<double> seen;
  std::string text;
  ASSERT_TRUE(PollMetrics(port, 15000ms, frames_are(kFrames), &seen, &text)) << text << "\n" << sup.Logs();
  // The counters grew while the take played (stats every 100 ms over ~0.8 s), in order.
  EXPECT_GE(seen.size(), 3u) << ::testing::PrintToString(seen);
  EXPECT_TRUE(std::is_sorted(seen.begin(), seen.end())) << ::testing::PrintToString(seen);
  std::printf("first run: missing bar0 %g, bar1 %g of %d sets\n",
              Sample(text, R"(holocap_capture_missing_total{bar="bar0"})").value_or(-1),
              Sample(text, R"(holocap_capture_missing_total{bar="bar1"})").value_or(-1), kFrames);
  // Each bar is in exactly one synchroniser state; bar_up is 1 exactly when that state is ok.
  for (const char* bar : {"bar0", "bar1"}) {
    double states = 0;
    for (const char* state : {"waiting", "ok", "out-of-sync", "silent"})
      states += Sample(text, fmt::format(R"(holocap_capture_bar_state{{bar="{}",state="{}"}})", bar, state)).value_or(-9);
    EXPECT_EQ(states, 1) << text;
    EXPECT_EQ(Sample(text, fmt::format(R"(holocap_capture_bar_up{{bar="{}"}})", bar)),
              Sample(text, fmt::format(R"(holocap_capture_bar_state{{bar="{}",state="ok"}})", bar)));
  }
  EXPECT_EQ(Sample(text, "holocap_capture_worker_generation"), 1);
  // The frame ring holds the last set: id 23, both views, the take's resolution.
  ASSERT_OK_AND_ASSIGN(ipc::ShmRingReader frames, ipc::ShmRingReader::Attach(ring + "-frames", -1));
  std::string payload;
  ASSERT_TRUE(frames.ReadLatest(&payload));
  ASSERT_OK_AND_ASSIGN(ipc::FrameSetMessage last, ipc::DecodeFrameSetMessage(payload));
  EXPECT_EQ(last.frame_id, static_cast<uint64_t>(kFrames - 1));
  ASSERT_EQ(last.set.frames.size() + last.missing.size() + last.excluded.size(), static_cast<size_t>(kBars));
  ASSERT_GE(last.set.frames.size(), 1u);
  EXPECT_EQ(last.set.frames[0].depth.width(), 320);  // the small studio's resolution
  EXPECT_EQ(last.set.frames[0].color.width(), 640);

  // kill -9 the capture worker: the supervisor sees it, restarts it, the take replays again.
  nlohmann::json capture;
  for (int i = 0; i < 100 && (capture = ChildStatus(dir / "status.json", "capture")).is_null(); ++i)
    std::this_thread::sleep_for(20ms);
  ASSERT_FALSE(capture.is_null()) << sup.Logs();
  const pid_t pid = capture.value("pid", 0);
  ASSERT_GT(pid, 0);
  // Wait for its prepared standby, so the restart is an activation.
  auto standby_ready = [&] {
    const nlohmann::json c = ChildStatus(dir / "status.json", "capture");
    return c.is_object() && c.contains("standby_pid") && !c["standby_pid"].is_null();
  };
  for (int i = 0; i < 250 && !standby_ready(); ++i) std::this_thread::sleep_for(20ms);
  ASSERT_EQ(kill(pid, SIGKILL), 0);
  seen.clear();
  ASSERT_TRUE(PollMetrics(port, 15000ms, frames_are(2 * kFrames), &seen, &text)) << text << "\n" << sup.Logs();
  EXPECT_TRUE(std::is_sorted(seen.begin(), seen.end())) << ::testing::PrintToString(seen);
  EXPECT_GE(seen.front(), kFrames) << "counters resume from the first run's totals";
  EXPECT_EQ(Sample(text, "holocap_capture_worker_generation"), 2);
  std::string newest;
  ASSERT_OK_AND_ASSIGN(ipc::ShmRingReader again, ipc::ShmRingReader::Attach(ring + "-frames", -1));
  ASSERT_TRUE(again.ReadLatest(&newest));
  ASSERT_OK_AND_ASSIGN(ipc::FrameSetMessage second, ipc::DecodeFrameSetMessage(newest));
  EXPECT_EQ(second.frame_id, static_cast<uint64_t>(2 * kFrames - 1)) << "frame ids go on after the restart";
  const nlohmann::json after = ChildStatus(dir / "status.json", "capture");
  ASSERT_TRUE(after.is_object()) << sup.Logs();
  EXPECT_EQ(after.value("restarts", -1), 1) << after.dump();
  EXPECT_NE(after.value("pid", 0), pid);
  EXPECT_THAT(after.value("last_exit", ""), HasSubstr("signal 9"));
  EXPECT_EQ(ChildStatus(dir / "status.json", "gateway").value("restarts", -1), 0);
  EXPECT_EQ(ChildStatus(dir / "status.json", "reconstruct").value("restarts", -1), 0);

  const std::optional<int> status = sup.Stop();
  ASSERT_TRUE(status.has_value()) << sup.Logs();
  EXPECT_TRUE(WIFEXITED(*status) && WEXITSTATUS(*status) == 0) << sup.Logs();
  EXPECT_FALSE(ipc::ShmRing::Open(ring + "-frames").ok()) << "the frame ring is removed on stop";
  EXPECT_FALSE(ipc::ShmRing::Open(ring + "-capture-stats").ok());
}

// reconstruct.source: capture: the Pipeline runs on the newest live frame set of the frame ring
// (4 bars of the small studio replaying a simulated CesiumMan take, looping, at quarter speed);
// a client receives meshes of the subject whose frame ids increase. The Pipeline's kernels compile
// and warm up first (minutes on PoCL under load, as in SupervisorTest.ReconstructWorkerStreams…).
TEST(CaptureWorkerTest, ReconstructWorkerRunsThePipelineOnLiveFrameSets) {
  holocap::testing::ScratchDir dir("holocap-capture-pipeline");
  const Take take = SimulateTake(dir.path(), 3, 4, "?loop=1&rate=0.25");
  const std::string ring = fmt::format("holocap-test-livepipe-{}", getpid());
  const uint16_t port = FreePort();
  std::string config = CaptureConfig(ring, port, dir / "status.json", take);
  config = std::regex_replace(config, std::regex("reconstruct: \\{fps: 30\\}"), "reconstruct: {source: capture}");
  config = std::regex_replace(config, std::regex("start_timeout_ms: 15000"), "start_timeout_ms: 300000\n  standby: false");
  ASSERT_THAT(config, HasSubstr("source: capture"));
  ASSERT_THAT(config, HasSubstr("standby: false"));
  holocap::testing::WriteFile(dir / "serve.yaml", config);
  SupervisorProcess sup(dir / "serve.yaml", dir.path());
  std::optional<ipc::ShmRing> meshes;
  const auto deadline = std::chrono::steady_clock::now() + 280s;
  while (std::chrono::steady_clock::now() < deadline && sup.Alive()) {
    if (!meshes) {
      Result<ipc::ShmRing> opened = ipc::ShmRing::Open(ring);
      if (opened.ok()) meshes = std::move(opened).value();
    }
    if (meshes && meshes->Snapshot().write_index >= 1) break;
    std::this_thread::sleep_for(50ms);
  }
  ASSERT_TRUE(meshes && meshes->Snapshot().write_index >= 1) << sup.Logs();
  test_support::StreamClient client(port, kToken);
  client.set_read_timeout(120s);
  ASSERT_TRUE(client.Join()) << sup.Logs();
  std::vector<uint64_t> ids;
  std::string last;
  for (int i = 0; i < 2; ++i) {
    const std::optional<uint64_t> id = client.NextFrameId(&last);
    ASSERT_TRUE(id.has_value()) << sup.Logs();
    ids.push_back(*id);
  }
  EXPECT_TRUE(std::is_sorted(ids.begin(), ids.end()) && std::adjacent_find(ids.begin(), ids.end()) == ids.end())
      << ::testing::PrintToString(ids);
  ASSERT_OK_AND_ASSIGN(const StreamHeader h, DecodeStreamHeader(last));
  ASSERT_OK_AND_ASSIGN(const TriangleMesh mesh,
                       DecodeDracoMesh(std::string_view(last).substr(kStreamHeaderBytes, h.geometry_bytes)));
  EXPECT_GT(mesh.vertices.size(), 500u);
  float lo = 1e9f, hi = -1e9f;
  for (const Eigen::Vector3f& v : mesh.vertices) {
    lo = std::min(lo, v.y());
    hi = std::max(hi, v.y());
  }
  EXPECT_GT(hi - lo, 1.0f) << "the subject's height (+Y up)";
  EXPECT_LT(hi - lo, 2.5f);
  // The reconstruct worker reads the frame ring as reader 0, newest only: it read each mesh's set
  // and skipped the ones that came while the Pipeline ran.
  ASSERT_OK_AND_ASSIGN(ipc::ShmRing frames, ipc::ShmRing::Open(ring + "-frames"));
  const ipc::ShmRingSnapshot fs = frames.Snapshot();
  std::printf("mesh frame ids %s; frame ring: %llu sets written, reconstruct read %llu, skipped %llu\n",
              ::testing::PrintToString(ids).c_str(), static_cast<unsigned long long>(fs.write_index),
              static_cast<unsigned long long>(fs.readers[0].reads),
              static_cast<unsigned long long>(fs.readers[0].skipped));
  EXPECT_GE(fs.readers[0].reads, 2u);
  EXPECT_LE(fs.readers[0].reads + fs.readers[0].skipped, fs.write_index);
  const std::optional<int> status = sup.Stop();
  ASSERT_TRUE(status.has_value()) << sup.Logs();
  EXPECT_TRUE(WIFEXITED(*status) && WEXITSTATUS(*status) == 0) << sup.Logs();
}

}  // namespace
}  // namespace holocap::server
