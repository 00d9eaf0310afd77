// The gateway against a Boost.Beast client in the test: hello/welcome, frames in order, and
// every limit of docs/stream-protocol.md with its close code or HTTP status (reliability.md §5,
// G14), while a good client keeps streaming; a stalled client never holds more than 2 frames.
#include "server/gateway/stream_server.h"

#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <algorithm>
#include <array>
#include <optional>
#include <random>
#include <thread>

#include "atlas/atlas_baker.h"
#include "atlas/atlas_kernels.h"
#include "capture/simulator/studio8_rig.h"
#include "capture/simulator/studio_simulator.h"
#include "capture/simulator/subject.h"
#include "core_cl/core_cl_kernels.h"
#include "fusion/device_views.h"
#include "fusion/fusion_kernels.h"
#include "server/gateway/atlas_jpeg.h"
#include "server/gateway/stream_header.h"
#include "server/gateway_test_meshes.h"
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

constexpr char kToken[] = "test-token-0123";

// test_support's client with this file's token and two stream checks.
class TestClient : public test_support::StreamClient {
 public:
  explicit TestClient(uint16_t port) : test_support::StreamClient(port, kToken) {}

  beast::error_code SendHello(const std::string& token = kToken) { return test_support::StreamClient::SendHello(token); }

  // One message; `text` tells its type.
  beast::error_code Read(std::string* message, bool* text = nullptr, std::chrono::milliseconds limit = 5000ms) {
    return ReadMessage(message, text, limit);
  }

  // Reads binary frames until one with id >= `id` arrives; returns its header.
  std::optional<StreamHeader> ReadFrameAtLeast(uint64_t id, std::vector<StreamHeader>* seen = nullptr) {
    for (int i = 0; i < 500; ++i) {
      std::string m;
      bool text = true;
      if (Read(&m, &text)) return std::nullopt;
      if (text) continue;
      Result<StreamHeader> h = DecodeStreamHeader(m);
      if (!h.ok()) return std::nullopt;
      if (seen) seen->push_back(*h);
      last_message = m;
      if (h->frame_id >= id) return *h;
    }
    return std::nullopt;
  }

  std::string last_message;
};

// A plain HTTP GET's whole response (a failed request fails the test).
http::response<http::string_body> Get(uint16_t port, const std::string& target) {
  auto res = test_support::HttpGetResponse(port, target);
  EXPECT_TRUE(res.has_value()) << "GET " << target;
  return res ? std::move(*res) : http::response<http::string_body>{};
}

class StreamServerTest : public ::testing::Test {
 protected:
  void StartServer(StreamServerOptions options = {}) {
    options.port = 0;
    options.token = kToken;
    options.handshake_timeout = std::chrono::milliseconds(options.handshake_timeout.count() == 5000 ? 2000 : options.handshake_timeout.count());
    ASSERT_OK_AND_ASSIGN(server_, StreamServer::Start(options));
    ASSERT_OK_AND_ASSIGN(mesh_, EncodeDracoMesh(test_meshes::WavyGrid(12, 5)));
  }

  uint64_t Publish() { return server_->Publish(mesh_, RealtimeNowNs()); }

  // The good client still receives a newly published frame, whole and decodable.
  void ExpectGoodClientStreams(TestClient& good) {
    const uint64_t id = Publish();
    const std::optional<StreamHeader> h = good.ReadFrameAtLeast(id);
    ASSERT_TRUE(h.has_value()) << "the good client stopped receiving";
    EXPECT_EQ(h->frame_id, id);
    ASSERT_OK_AND_ASSIGN(const TriangleMesh m,
                         DecodeDracoMesh(std::string_view(good.last_message).substr(h->header_bytes, h->geometry_bytes)));
    EXPECT_EQ(m.vertices.size(), mesh_.points);
  }

  std::unique_ptr<StreamServer> server_;
  DracoMesh mesh_;
};

TEST_F(StreamServerTest, WelcomeThenFramesInOrder) {
  StartServer({.fps = 25});
  TestClient client(server_->port());
  ASSERT_FALSE(client.Connect());
  ASSERT_FALSE(client.SendHello());
  std::string text;
  bool is_text = false;
  ASSERT_FALSE(client.Read(&text, &is_text));
  ASSERT_TRUE(is_text);
  const nlohmann::json w = nlohmann::json::parse(text);
  EXPECT_EQ(w["type"], "welcome");
  EXPECT_EQ(w["protocol"], 1);
  EXPECT_EQ(w["fps"], 25.0);
  EXPECT_EQ(w["units"], "m");
  EXPECT_EQ(w["up"], "+Y");
  EXPECT_EQ(w["header_bytes"], 40);

  std::vector<uint64_t> published;
  for (int k = 0; k < 5; ++k) {
    published.push_back(Publish());
    std::this_thread::sleep_for(20ms);
  }
  std::vector<StreamHeader> seen;
  ASSERT_TRUE(client.ReadFrameAtLeast(published.back(), &seen).has_value());
  ASSERT_FALSE(seen.empty());
  for (size_t i = 1; i < seen.size(); ++i) EXPECT_GT(seen[i].frame_id, seen[i - 1].frame_id);
  for (const StreamHeader& h : seen) {
    EXPECT_EQ(h.geometry_bytes, mesh_.bytes.size());
    EXPECT_EQ(h.texture_bytes, 0u);
    EXPECT_TRUE(h.flags & kStreamFlagVertexColor);
  }
  ASSERT_OK_AND_ASSIGN(const TriangleMesh m, DecodeDracoMesh(std::string_view(client.last_message).substr(40)));
  EXPECT_EQ(m.vertices.size(), 144u);

  const nlohmann::json status = nlohmann::json::parse(Get(server_->port(), "/status").body());
  EXPECT_EQ(status["clients"], 1);
  EXPECT_EQ(status["frames_in"], 5);
  EXPECT_EQ(status["latest_frame_id"], published.back());
  EXPECT_EQ(status["recent_frames"].back()["vertices"], 144);
  const http::response<http::string_body> metrics = Get(server_->port(), "/metrics");
  EXPECT_THAT(std::string(metrics[http::field::content_type]), HasSubstr("text/plain"));
  EXPECT_THAT(metrics.body(), HasSubstr("holocap_stream_frames_in_total 5"));
  EXPECT_THAT(metrics.body(), HasSubstr("holocap_stream_clients 1"));
}

// An atlas-like image in the baker's layout (atlas/atlas_layout.h): 8 × 8 texel squares, each
// split on its diagonal between two triangles (A: i >= j, B: i < j). Triangle t's colour drifts
// slowly with t (consecutive triangles are neighbours on the surface) plus a seeded per-triangle
// offset of ±16 levels and a shading gradient inside the triangle, so the image has the hard
// square and diagonal edges of a real atlas.
ColorImage AtlasLikeImage(int width, int height) {
  constexpr int kSquare = 8;
  ColorImage img(width, height);
  const int per_row = width / kSquare;
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> offset(-16, 16);
  std::vector<std::array<int, 3>> jitter(2 * static_cast<size_t>(per_row) * (height / kSquare));
  for (auto& j : jitter) j = {offset(rng), offset(rng), offset(rng)};
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) {
      const int i = x % kSquare, j = y % kSquare;
      const int t = 2 * ((y / kSquare) * per_row + x / kSquare) + (i >= j ? 0 : 1);
      const double r = 150 + 60 * std::sin(0.05 * t), g = 110 + 50 * std::sin(0.031 * t + 1),
                   b = 90 + 40 * std::cos(0.023 * t);
      const int shade = 2 * i - 2 * j;
      auto level = [](double v) { return static_cast<uint8_t>(std::clamp(v, 0.0, 255.0)); };
      img.at(x, y) = {level(r + jitter[t][0] + shade), level(g + jitter[t][1] + shade), level(b + jitter[t][2] + shade)};
    }
  return img;
}

TEST_F(StreamServerTest, TexturedFrameCarriesTheAtlasJpeg) {
  StartServer();
  TestClient client(server_->port());
  ASSERT_TRUE(client.Join());
  // A textured mesh: UVs per corner into an atlas-like image.
  TriangleMesh mesh = test_meshes::WavyGrid(10, 6);
  for (size_t f = 0; f < mesh.triangles.size(); ++f)
    for (int k = 0; k < 3; ++k) {
      const Eigen::Vector3f& p = mesh.vertices[mesh.triangles[f][k]];
      mesh.corner_uvs.emplace_back(0.5f * (p.x() + 0.5f) + (f % 2 ? 0.5f : 0.0f), p.z() + 0.5f);
    }
  mesh.texture = AtlasLikeImage(256, 128);
  ASSERT_OK_AND_ASSIGN(const DracoMesh drc, EncodeDracoMesh(mesh));
  ASSERT_TRUE(drc.has_uvs);
  ASSERT_OK_AND_ASSIGN(const std::string jpeg, EncodeAtlasJpeg(mesh.texture, 85));
  const uint64_t id = server_->Publish(drc, jpeg, RealtimeNowNs(), 41);
  const std::optional<StreamHeader> h = client.ReadFrameAtLeast(id);
  ASSERT_TRUE(h.has_value());
  EXPECT_EQ(h->frame_id, 41u);
  EXPECT_EQ(h->texture_bytes, jpeg.size());
  ASSERT_GT(h->texture_bytes, 0u);
  EXPECT_FALSE(h->flags & kStreamFlagVertexColor);
  const std::string_view message(client.last_message);
  ASSERT_OK_AND_ASSIGN(const TriangleMesh back, DecodeDracoMesh(message.substr(h->header_bytes, h->geometry_bytes)));
  EXPECT_EQ(back.corner_uvs.size(), 3 * mesh.triangles.size());
  const std::string_view tex = message.substr(h->header_bytes + h->geometry_bytes, h->texture_bytes);
  ASSERT_GE(tex.size(), 4u);
  EXPECT_EQ(static_cast<uint8_t>(tex[0]), 0xFF);  // SOI
  EXPECT_EQ(static_cast<uint8_t>(tex[1]), 0xD8);
  EXPECT_EQ(static_cast<uint8_t>(tex[tex.size() - 2]), 0xFF);  // EOI
  EXPECT_EQ(static_cast<uint8_t>(tex[tex.size() - 1]), 0xD9);

  // Decoded independently of atlas_jpeg.cc: the atlas size, RGB order, within the JPEG error.
  const std::vector<uint8_t> bytes(tex.begin(), tex.end());
  const cv::Mat bgr = cv::imdecode(bytes, cv::IMREAD_COLOR);
  ASSERT_EQ(bgr.cols, mesh.texture.width());
  ASSERT_EQ(bgr.rows, mesh.texture.height());
  double sum = 0;
  for (int y = 0; y < bgr.rows; ++y)
    for (int x = 0; x < bgr.cols; ++x) {
      const cv::Vec3b& b = bgr.at<cv::Vec3b>(y, x);
      const Rgb8 want = mesh.texture.at(x, y);
      sum += std::abs(b[2] - want.r) + std::abs(b[1] - want.g) + std::abs(b[0] - want.b);
    }
  const double mad = sum / (3.0 * bgr.rows * bgr.cols);
  RecordProperty("jpeg_q85_mean_abs_diff_x100", static_cast<int>(mad * 100));
  EXPECT_LT(mad, 6.0) << "mean absolute difference in levels at quality 85";
  ASSERT_OK_AND_ASSIGN(const ColorImage ours, DecodeAtlasJpeg(tex));
  EXPECT_EQ(ours.width(), mesh.texture.width());
  EXPECT_EQ(ours.at(3, 3), (Rgb8{bgr.at<cv::Vec3b>(3, 3)[2], bgr.at<cv::Vec3b>(3, 3)[1], bgr.at<cv::Vec3b>(3, 3)[0]}));

  const nlohmann::json status = nlohmann::json::parse(Get(server_->port(), "/status").body());
  EXPECT_EQ(status["recent_frames"].back()["texture_bytes"], jpeg.size());
  EXPECT_EQ(status["recent_frames"].back()["vertices"], drc.points);
}

// The real baker's atlas (CesiumMan's ground-truth mesh in one simulated frame of the small
// studio, as OutputStage bakes it for the worker) through the stream: the JPEG decodes to the
// atlas size within the JPEG error, and the UVs decode onto the same triangles.
TEST_F(StreamServerTest, BakedAtlasArrivesAsJpegWithinTheJpegError) {
  ASSERT_OK_AND_ASSIGN(cl::Context ctx, cl::Context::Create());
  ASSERT_OK_AND_ASSIGN(std::unique_ptr<cl::ProgramRegistry> registry,
                       cl::ProgramRegistry::Create(ctx, {core_cl::EmbeddedKernels(), fusion::EmbeddedKernels(),
                                                         atlas::EmbeddedKernels()}));
  capture::StudioSimulatorOptions o;
  o.sensor.enabled = false;
  o.render_floor = false;
  ASSERT_OK_AND_ASSIGN(auto subject, capture::MakeSubject("cesiumman", testing::SourceDir()));
  ASSERT_OK_AND_ASSIGN(auto sim, capture::StudioSimulator::Create(capture::MakeStudio8Rig(capture::Studio8Size::kSmall),
                                                                  std::move(subject), o));
  ASSERT_OK_AND_ASSIGN(const capture::SimulatedFrame frame, sim->Render(0));
  fusion::DeviceViews views;
  ASSERT_OK(fusion::BuildViews(*registry, frame.frame_set, sim->rig(), {}, &views));
  TriangleMesh mesh = frame.ground_truth;
  ASSERT_OK_AND_ASSIGN(atlas::AtlasBaker baker, atlas::AtlasBaker::Create(*registry, {}));
  ASSERT_OK(baker.Bake(views, sim->rig(), &mesh));
  ASSERT_TRUE(mesh.textured());

  StartServer();
  TestClient client(server_->port());
  ASSERT_TRUE(client.Join());
  ASSERT_OK_AND_ASSIGN(const DracoMesh drc, EncodeDracoMesh(mesh));
  ASSERT_TRUE(drc.has_uvs);
  ASSERT_OK_AND_ASSIGN(const std::string jpeg, EncodeAtlasJpeg(mesh.texture, 85));
  const uint64_t id = server_->Publish(drc, jpeg, RealtimeNowNs(), 7);
  const std::optional<StreamHeader> h = client.ReadFrameAtLeast(id);
  ASSERT_TRUE(h.has_value());
  ASSERT_GT(h->texture_bytes, 0u);
  const std::string_view message(client.last_message);
  const std::string_view tex = message.substr(h->header_bytes + h->geometry_bytes, h->texture_bytes);
  const std::vector<uint8_t> bytes(tex.begin(), tex.end());
  const cv::Mat bgr = cv::imdecode(bytes, cv::IMREAD_COLOR);
  ASSERT_EQ(bgr.cols, mesh.texture.width());
  ASSERT_EQ(bgr.rows, mesh.texture.height());
  // Over the texels the triangles own (atlas/atlas_layout.h: pair p at square (p mod n, p div n)),
  // not the empty rest of the power-of-two image.
  const int square = baker.options().layout.square_texels, per_row = bgr.cols / square;
  const int64_t pairs = (static_cast<int64_t>(mesh.num_triangles()) + 1) / 2;
  double sum = 0;
  int64_t owned = 0;
  for (int y = 0; y < bgr.rows; ++y)
    for (int x = 0; x < bgr.cols; ++x) {
      if (static_cast<int64_t>(y / square) * per_row + x / square >= pairs) continue;
      const cv::Vec3b& b = bgr.at<cv::Vec3b>(y, x);
      const Rgb8 want = mesh.texture.at(x, y);
      sum += std::abs(b[2] - want.r) + std::abs(b[1] - want.g) + std::abs(b[0] - want.b);
      ++owned;
    }
  ASSERT_GE(owned, 64 * pairs - 64);
  const double mad = sum / (3.0 * static_cast<double>(owned));
  RecordProperty("baked_atlas_q85_mean_abs_diff_x100", static_cast<int>(mad * 100));
  RecordProperty("baked_atlas_size", fmt::format("{}x{}", bgr.cols, bgr.rows));
  RecordProperty("baked_atlas_triangles", static_cast<int>(mesh.num_triangles()));
  RecordProperty("baked_atlas_jpeg_bytes", static_cast<int>(jpeg.size()));
  EXPECT_LT(mad, 6.0) << "mean absolute difference in levels at quality 85, " << bgr.cols << "x" << bgr.rows;
  ASSERT_OK_AND_ASSIGN(const TriangleMesh back, DecodeDracoMesh(message.substr(h->header_bytes, h->geometry_bytes)));
  EXPECT_EQ(back.triangles.size(), mesh.triangles.size());
  EXPECT_EQ(back.corner_uvs.size(), 3 * mesh.triangles.size());
}

TEST(AtlasJpegTest, QualityTradesSizeForErrorAndBadInputsFail) {
  const ColorImage atlas = AtlasLikeImage(128, 128);
  size_t last_size = 0;
  for (int q : {30, 85, 98}) {
    ASSERT_OK_AND_ASSIGN(const std::string jpeg, EncodeAtlasJpeg(atlas, q));
    EXPECT_GT(jpeg.size(), last_size) << "quality " << q;
    last_size = jpeg.size();
  }
  EXPECT_EQ(EncodeAtlasJpeg(atlas, 0).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(EncodeAtlasJpeg(atlas, 101).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(EncodeAtlasJpeg(ColorImage{}, 85).status().code(), StatusCode::kInvalidArgument);
  EXPECT_FALSE(DecodeAtlasJpeg("not a jpeg").ok());
  EXPECT_FALSE(DecodeAtlasJpeg("").ok());
}

TEST_F(StreamServerTest, WrongTokenClosesWithPolicyCodeAndOthersKeepStreaming) {
  StartServer();
  TestClient good(server_->port());
  ASSERT_TRUE(good.Join());
  TestClient bad(server_->port());
  ASSERT_FALSE(bad.Connect());
  ASSERT_FALSE(bad.SendHello("wrong-token-0123"));
  EXPECT_EQ(bad.ReadUntilClosed(), kClosePolicy);
  TestClient shorter(server_->port());
  ASSERT_FALSE(shorter.Connect());
  ASSERT_FALSE(shorter.SendHello(""));
  EXPECT_EQ(shorter.ReadUntilClosed(), kClosePolicy);
  ExpectGoodClientStreams(good);
  EXPECT_EQ(server_->stats().clients, 1);
}

TEST_F(StreamServerTest, BadHelloAndBinaryFromClientAreClosed) {
  StartServer();
  TestClient good(server_->port());
  ASSERT_TRUE(good.Join());
  struct Case {
    std::string message;
    bool binary;
    int code;
  };
  const std::vector<Case> cases = {
      {"not json", false, kClosePolicy},
      {R"({"type":"subscribe"})", false, kClosePolicy},
      {R"({"type":"hello","protocol":2,"token":"test-token-0123"})", false, kClosePolicy},
      {"HCM1 binary from a client", true, kCloseUnsupportedData},
      {"\xff\xfe not utf-8", false, kCloseInvalidUtf8},
  };
  for (const Case& c : cases) {
    TestClient bad(server_->port());
    ASSERT_FALSE(bad.Connect());
    ASSERT_FALSE(bad.Send(c.message, c.binary));
    EXPECT_EQ(bad.ReadUntilClosed(), c.code) << c.message;
  }
  ExpectGoodClientStreams(good);
}

// A masked client frame header (mask key 0, so the payload goes as is) for `length` bytes.
std::string FrameHeader(uint8_t first_byte, uint64_t length) {
  std::string h(1, static_cast<char>(first_byte));
  if (length < 126) {
    h += static_cast<char>(0x80 | length);
  } else if (length <= 0xffff) {
    h += static_cast<char>(0x80 | 126);
    for (int i = 1; i >= 0; --i) h += static_cast<char>((length >> (8 * i)) & 0xff);
  } else {
    h += static_cast<char>(0x80 | 127);
    for (int i = 7; i >= 0; --i) h += static_cast<char>((length >> (8 * i)) & 0xff);
  }
  return h + std::string(4, '\0');
}

TEST_F(StreamServerTest, OversizedMessageClosesWithTooBig) {
  StartServer({.max_inbound_message_bytes = 64 * 1024});
  TestClient good(server_->port());
  ASSERT_TRUE(good.Join());
  // The server must refuse on the frame header, before reading the payload. (Sending the whole
  // payload would race the server's close against TCP: unread data turns the close into a reset.)
  TestClient big(server_->port());
  ASSERT_FALSE(big.Connect());
  beast::error_code ec;
  net::write(big.socket(), net::buffer(FrameHeader(0x81, 64 * 1024 + 1)), ec);
  ASSERT_FALSE(ec);
  EXPECT_EQ(big.ReadUntilClosed(), kCloseTooBig);
  // After the hello, as a fragmented message: 60 KiB arrive whole, the next fragment would pass 64 KiB.
  TestClient big2(server_->port());
  ASSERT_TRUE(big2.Join());
  const std::string first = FrameHeader(0x01, 60 * 1024) + std::string(60 * 1024, 'a');
  net::write(big2.socket(), net::buffer(first + FrameHeader(0x80, 8 * 1024)), ec);
  ASSERT_FALSE(ec);
  EXPECT_EQ(big2.ReadUntilClosed(), kCloseTooBig);
  // Just under the limit is fine.
  TestClient fits(server_->port());
  ASSERT_TRUE(fits.Join());
  ASSERT_FALSE(fits.Send(R"({"type":"ping","pad":")" + std::string(60 * 1024, 'p') + "\"}"));
  std::string pong;
  ASSERT_FALSE(fits.Read(&pong));
  EXPECT_THAT(pong, HasSubstr("pong"));
  ExpectGoodClientStreams(good);
}

TEST_F(StreamServerTest, MalformedFramesCloseWithProtocolError) {
  StartServer();
  TestClient good(server_->port());
  ASSERT_TRUE(good.Join());
  // Raw frames written under the WebSocket layer (RFC 6455 §5.1–5.5).
  const std::vector<std::string> frames = {
      std::string("\x81\x05hello", 7),                          // unmasked client frame
      std::string("\xc1\x80\x01\x02\x03\x04", 6),               // RSV1 without an extension
      std::string("\x83\x80\x01\x02\x03\x04", 6),               // reserved opcode 3
      std::string("\x09\x80\x01\x02\x03\x04", 6),               // fragmented ping (FIN = 0)
      std::string("\x80\x80\x01\x02\x03\x04", 6),               // continuation without a start
      std::string("\x89\xfe\x00\x7e", 4) + std::string(4 + 126, '\0'),  // 126-byte ping
  };
  for (size_t i = 0; i < frames.size(); ++i) {
    TestClient bad(server_->port());
    ASSERT_FALSE(bad.Connect());
    beast::error_code ec;
    net::write(bad.socket(), net::buffer(frames[i]), ec);
    ASSERT_FALSE(ec);
    EXPECT_EQ(bad.ReadUntilClosed(), kCloseProtocolError) << "frame " << i;
  }
  ExpectGoodClientStreams(good);
}

TEST_F(StreamServerTest, BadOriginIsRefusedAtTheUpgrade) {
  StartServer({.allowed_origins = {"https://studio.example"}});
  TestClient good(server_->port());
  ASSERT_TRUE(good.Join());
  TestClient evil(server_->port());
  EXPECT_TRUE(evil.Connect("https://evil.example"));
  EXPECT_EQ(evil.response().result(), http::status::forbidden);
  TestClient allowed(server_->port());
  EXPECT_FALSE(allowed.Connect("https://studio.example"));
  ASSERT_FALSE(allowed.SendHello());
  std::string welcome;
  EXPECT_FALSE(allowed.Read(&welcome));
  ExpectGoodClientStreams(good);
  EXPECT_GE(server_->stats().rejected, 1u);
}

TEST_F(StreamServerTest, ConnectionLimitAndHelloTimeout) {
  StartServer({.max_clients = 2, .handshake_timeout = 300ms});
  TestClient a(server_->port()), b(server_->port()), c(server_->port());
  ASSERT_TRUE(a.Join());
  ASSERT_FALSE(b.Connect());  // no hello: closed after the handshake timeout
  EXPECT_TRUE(c.Connect());
  EXPECT_EQ(c.response().result(), http::status::service_unavailable);
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(b.ReadUntilClosed(), kClosePolicy);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 2s);
  ExpectGoodClientStreams(a);
  // The silent client's slot is free again.
  std::this_thread::sleep_for(100ms);
  TestClient d(server_->port());
  ASSERT_TRUE(d.Join());
}

TEST_F(StreamServerTest, IdleClientIsDisconnected) {
  StartServer({.idle_timeout = 400ms});
  TestClient good(server_->port());
  ASSERT_TRUE(good.Join());
  TestClient idle(server_->port());
  ASSERT_TRUE(idle.Join());
  ASSERT_EQ(server_->stats().clients, 2);
  // `idle` runs no I/O now, so it answers no ping; `good` reads (and answers pings) meanwhile.
  const auto t0 = std::chrono::steady_clock::now();
  while (std::chrono::steady_clock::now() - t0 < 1500ms) {
    Publish();
    ASSERT_TRUE(good.ReadFrameAtLeast(0).has_value());
    std::this_thread::sleep_for(50ms);
  }
  EXPECT_EQ(server_->stats().clients, 1) << "the idle client was dropped, the reading one kept";
  ExpectGoodClientStreams(good);
}

TEST_F(StreamServerTest, ControlMessageRateLimit) {
  StartServer({.max_control_messages_per_second = 20});
  TestClient client(server_->port());
  ASSERT_TRUE(client.Join());
  for (int i = 0; i < 5; ++i) ASSERT_FALSE(client.Send(R"({"type":"ping"})"));
  std::string pong;
  ASSERT_FALSE(client.Read(&pong));
  EXPECT_THAT(pong, HasSubstr("pong"));
  // 60 in a burst: over 20 within one second even if the burst straddles a window boundary.
  for (int i = 0; i < 60; ++i) client.Send(R"({"type":"ping"})").message();
  EXPECT_EQ(client.ReadUntilClosed(), kClosePolicy);
}

TEST_F(StreamServerTest, StaticFilesWithoutTraversal) {
  testing::ScratchDir web("holocap-gateway-web");
  testing::WriteFile(web / "index.html", "<html>viewer</html>");
  testing::WriteFile(web / "js/app.js", "export {};");
  testing::WriteFile(web.path().parent_path() / "holocap-gateway-secret.txt", "secret");
  StartServer({.web_root = web.path().string()});
  const auto index = Get(server_->port(), "/");
  EXPECT_EQ(index.result(), http::status::ok);
  EXPECT_EQ(index.body(), "<html>viewer</html>");
  const auto js = Get(server_->port(), "/js/app.js?v=1");
  EXPECT_EQ(js.result(), http::status::ok);
  EXPECT_THAT(std::string(js[http::field::content_type]), HasSubstr("javascript"));
  EXPECT_NE(Get(server_->port(), "/../holocap-gateway-secret.txt").result(), http::status::ok);
  EXPECT_NE(Get(server_->port(), "/js/../../holocap-gateway-secret.txt").result(), http::status::ok);
  EXPECT_EQ(Get(server_->port(), "/missing.js").result(), http::status::not_found);
  std::filesystem::remove(web.path().parent_path() / "holocap-gateway-secret.txt");
}

TEST_F(StreamServerTest, StalledClientHoldsAtMostTwoFramesAndDoesNotSlowOthers) {
  StartServer({.slow_client_timeout = 60s});  // kept connected here, however slow the machine
  // A larger mesh with seeded colours (incompressible), so the stalled client's socket buffers
  // fill within a few dozen frames.
  ASSERT_OK_AND_ASSIGN(mesh_, EncodeDracoMesh(test_meshes::WavyGrid(120, 9), {.position_bits = 16}));
  ASSERT_GT(mesh_.bytes.size(), 40000u);
  TestClient fast(server_->port()), stalled(server_->port());
  ASSERT_TRUE(fast.Join());
  ASSERT_FALSE(stalled.Connect("", 4096));
  ASSERT_FALSE(stalled.SendHello());  // and never reads again

  constexpr int kFrames = 300;
  std::atomic<uint64_t> last{0};
  std::thread publisher([&] {
    for (int k = 0; k < kFrames; ++k) {
      last = Publish();
      std::this_thread::sleep_for(2ms);
    }
  });
  std::vector<StreamHeader> seen;
  // The fast client keeps receiving while the stalled one's queue is full.
  while (seen.empty() || seen.back().frame_id + 1 < kFrames) {
    if (!fast.ReadFrameAtLeast(seen.empty() ? 0 : seen.back().frame_id + 1, &seen)) break;
  }
  publisher.join();
  ASSERT_FALSE(seen.empty());
  EXPECT_EQ(seen.back().frame_id, static_cast<uint64_t>(kFrames - 1)) << "the fast client got the newest frame";
  for (size_t i = 1; i < seen.size(); ++i) EXPECT_GT(seen[i].frame_id, seen[i - 1].frame_id);
  const StreamServerStats stats = server_->stats();
  EXPECT_LE(stats.max_held_frames, 2);
  EXPECT_EQ(stats.max_held_frames, 2) << "the stalled client's queue filled (the test is not vacuous)";
  EXPECT_GT(stats.frames_dropped, 0u);
  EXPECT_EQ(stats.clients, 2);
}

TEST_F(StreamServerTest, ClientThatStopsReadingIsDisconnectedAfterTheSlowTimeout) {
  StartServer({.slow_client_timeout = 300ms});
  ASSERT_OK_AND_ASSIGN(mesh_, EncodeDracoMesh(test_meshes::WavyGrid(120, 9), {.position_bits = 16}));
  TestClient fast(server_->port()), stalled(server_->port());
  ASSERT_TRUE(fast.Join());
  ASSERT_FALSE(stalled.Connect("", 4096));
  ASSERT_FALSE(stalled.SendHello());
  for (int i = 0; i < 200 && server_->stats().clients < 2; ++i) std::this_thread::sleep_for(10ms);
  ASSERT_EQ(server_->stats().clients, 2);
  std::atomic<bool> stop{false};
  std::thread publisher([&] {
    for (int k = 0; k < 1000 && !stop; ++k) {
      Publish();
      std::this_thread::sleep_for(3ms);
    }
  });
  const auto t0 = std::chrono::steady_clock::now();
  uint64_t next = 0;
  while (std::chrono::steady_clock::now() - t0 < 5s && server_->stats().clients > 1) {
    const std::optional<StreamHeader> h = fast.ReadFrameAtLeast(next);
    ASSERT_TRUE(h.has_value()) << "the fast client kept receiving";
    next = h->frame_id + 1;
  }
  stop = true;
  publisher.join();
  EXPECT_EQ(server_->stats().clients, 1) << "the stalled client was disconnected";
  EXPECT_LE(server_->stats().max_held_frames, 2);
  EXPECT_THAT(Get(server_->port(), "/metrics").body(), HasSubstr("holocap_stream_rejected_total{reason=\"slow\"} 1"));
  ExpectGoodClientStreams(fast);
}

TEST_F(StreamServerTest, StopClosesClientsWithGoingAway) {
  StartServer();
  TestClient client(server_->port());
  ASSERT_TRUE(client.Join());
  int code = 0;
  std::thread reader([&] { code = client.ReadUntilClosed(); });
  const auto t0 = std::chrono::steady_clock::now();
  server_->Stop();
  reader.join();
  EXPECT_EQ(code, kCloseGoingAway);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 1s) << "Stop waits only for the close handshake";
}

TEST(StreamServerOptionsTest, RejectsMissingTokenAndBadValues) {
  EXPECT_EQ(StreamServerOptions{}.Validate().code(), StatusCode::kInvalidArgument);
  EXPECT_THAT(StreamServerOptions{}.Validate().message(), HasSubstr("HOLOCAP_TOKEN"));
  EXPECT_FALSE((StreamServerOptions{.token = "t", .fps = 0}).Validate().ok());
  EXPECT_FALSE((StreamServerOptions{.token = "t", .max_clients = 0}).Validate().ok());
  EXPECT_FALSE((StreamServerOptions{.token = "t", .web_root = "/nonexistent/web"}).Validate().ok());
  EXPECT_FALSE(StreamServer::Start({.bind_address = "not-an-ip", .token = "t"}).ok());
}

}  // namespace
}  // namespace holocap::server
