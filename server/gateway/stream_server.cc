#include "server/gateway/stream_server.h"

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <deque>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <sstream>
#include <thread>
#include <unordered_map>

#include "server/gateway/gateway_metrics.h"
#include "server/gateway/stream_header.h"
#include "server/version.h"

namespace holocap::server {
namespace {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using Clock = std::chrono::steady_clock;

// One published mesh, shared by every client's queue (never copied per client).
struct Frame {
  std::string bytes;  // HCM1 header + .drc + atlas JPEG (if any)
  uint64_t frame_id = 0;
  uint64_t capture_time_ns = 0;
  uint32_t points = 0, faces = 0, geometry_bytes = 0, texture_bytes = 0;
  Clock::time_point published;
};
using FramePtr = std::shared_ptr<const Frame>;

bool ConstantTimeEquals(std::string_view a, std::string_view b) {
  // Length is not secret; the content comparison does not stop at the first difference.
  if (a.size() != b.size()) return false;
  unsigned char diff = 0;
  for (size_t i = 0; i < a.size(); ++i) diff |= static_cast<unsigned char>(a[i] ^ b[i]);
  return diff == 0;
}

std::string_view ContentType(const std::filesystem::path& p) {
  const std::string ext = p.extension().string();
  if (ext == ".html") return "text/html; charset=utf-8";
  if (ext == ".js" || ext == ".mjs") return "text/javascript; charset=utf-8";
  if (ext == ".wasm") return "application/wasm";
  if (ext == ".css") return "text/css; charset=utf-8";
  if (ext == ".json") return "application/json";
  if (ext == ".png") return "image/png";
  if (ext == ".jpg" || ext == ".jpeg") return "image/jpeg";
  if (ext == ".svg") return "image/svg+xml";
  if (ext == ".drc") return "application/octet-stream";
  return "application/octet-stream";
}

class WsSession;

}  // namespace

struct StreamServer::Impl {
  // Declared before the io_context so that they outlive it: destroying the io_context destroys
  // pending handlers, which own sessions whose destructors touch these.
  StreamServerOptions options;
  uint16_t port = 0;
  std::vector<std::string> origins;
  GatewayMetrics metrics;
  std::atomic<bool> stopped{false};

  // io thread only.
  std::unordered_map<WsSession*, std::weak_ptr<WsSession>> sessions;
  FramePtr latest;
  int streaming = 0;

  // Shared with Publish / stats callers.
  std::atomic<uint64_t> next_frame_id{0};
  std::atomic<uint64_t> frames_in{0}, frames_out{0}, frames_dropped{0}, bytes_sent{0}, rejected{0};
  std::atomic<int> clients{0}, max_held{0};
  mutable std::mutex recent_mutex;
  std::deque<FramePtr> recent;  // the last kRecent frames, for /status

  net::io_context ioc{1};
  tcp::acceptor acceptor{ioc};
  std::thread thread;

  static constexpr size_t kRecent = 64;

  std::vector<std::shared_ptr<WsSession>> LiveSessions() const {
    std::vector<std::shared_ptr<WsSession>> live;
    for (const auto& [ptr, weak] : sessions) {
      if (std::shared_ptr<WsSession> s = weak.lock()) live.push_back(std::move(s));
    }
    return live;
  }
  void DoAccept();
  void Broadcast(const FramePtr& frame);
  std::string WelcomeJson() const;
  std::string StatusJson() const;
  void NoteHeld(int held) {
    int prev = max_held.load();
    while (held > prev && !max_held.compare_exchange_weak(prev, held)) {
    }
  }
};

namespace {

// A WebSocket client on /stream. Lives on the io thread; owned by its pending handlers.
class WsSession : public std::enable_shared_from_this<WsSession> {
 public:
  WsSession(beast::tcp_stream&& stream, StreamServer::Impl* server)
      : ws_(std::move(stream)), hello_timer_(ws_.get_executor()), server_(server) {}

  ~WsSession() {
    server_->sessions.erase(this);
    if (streaming_) {
      --server_->streaming;
      server_->clients.store(server_->streaming);
      server_->metrics.clients->Decrement();
    }
  }

  void Start(http::request<http::string_body> req) {
    server_->sessions[this] = weak_from_this();
    beast::get_lowest_layer(ws_).expires_never();
    websocket::stream_base::timeout t;
    t.handshake_timeout = server_->options.handshake_timeout;
    t.idle_timeout = server_->options.idle_timeout;
    t.keep_alive_pings = true;
    ws_.set_option(t);
    ws_.set_option(websocket::stream_base::decorator([](websocket::response_type& res) {
      res.set(http::field::server, std::string("holocap/") + kVersion);
    }));
    ws_.read_message_max(server_->options.max_inbound_message_bytes);
    ws_.async_accept(req, [self = shared_from_this()](beast::error_code ec) { self->OnAccept(ec); });
  }

  // A new mesh: becomes the waiting frame (replacing an older one) and is written when the
  // current write finishes.
  void Offer(const FramePtr& frame) {
    if (!streaming_ || closing_) return;
    if (in_flight_ && Clock::now() - write_started_ > server_->options.slow_client_timeout) {
      // One message has been stuck longer than the limit: the peer stopped reading. A close
      // frame cannot get past the full send buffer, so end the connection.
      ++server_->rejected;
      server_->metrics.rejected_slow->Increment();
      spdlog::info("gateway: closing a client that read nothing for {} ms",
                   server_->options.slow_client_timeout.count());
      closing_ = close_sent_ = true;
      pending_.reset();
      text_queue_.clear();
      Abort();
      return;
    }
    if (pending_) {
      ++server_->frames_dropped;
      server_->metrics.client_latest_drops->Increment();
    }
    pending_ = frame;
    server_->NoteHeld((in_flight_ ? 1 : 0) + 1);
    MaybeWrite();
  }

  // Closes the socket (pending operations fail; used for stuck clients and after the loop stops).
  void Abort() { beast::get_lowest_layer(ws_).close(); }

  void Close(uint16_t code, std::string reason) {
    if (closing_) return;
    closing_ = true;
    close_reason_ = websocket::close_reason(static_cast<websocket::close_code>(code), reason);
    pending_.reset();
    text_queue_.clear();
    MaybeWrite();
  }

 private:
  void OnAccept(beast::error_code ec) {
    if (ec) {
      spdlog::debug("gateway: WebSocket accept failed: {}", ec.message());
      return;
    }
    hello_timer_.expires_after(server_->options.handshake_timeout);
    hello_timer_.async_wait([self = shared_from_this()](beast::error_code ec) {
      if (ec || self->streaming_) return;
      ++self->server_->rejected;
      self->server_->metrics.rejected_protocol->Increment();
      self->Close(kClosePolicy, "no hello within the handshake timeout");
    });
    DoRead();
  }

  void DoRead() {
    ws_.async_read(read_buffer_, [self = shared_from_this()](beast::error_code ec, size_t) { self->OnRead(ec); });
  }

  void OnRead(beast::error_code ec) {
    if (ec) {
      // Closed by the peer, or failed by Beast, which has already sent the close code for
      // protocol errors (1002), bad UTF-8 (1007) and messages over read_message_max (1009).
      if (ec != websocket::error::closed && ec != net::error::operation_aborted) {
        ++server_->rejected;
        server_->metrics.rejected_protocol->Increment();
        spdlog::debug("gateway: client read failed: {}", ec.message());
      }
      hello_timer_.cancel();
      return;
    }
    const std::string text = beast::buffers_to_string(read_buffer_.data());
    read_buffer_.consume(read_buffer_.size());
    if (closing_) return DoRead();  // drain until the peer answers our close
    if (!ws_.got_text()) {
      Reject(server_->metrics.rejected_protocol, kCloseUnsupportedData, "binary messages are not accepted");
      return DoRead();
    }
    // Rate limit on control messages (reliability.md §5).
    const Clock::time_point now = Clock::now();
    if (now - window_start_ > std::chrono::seconds(1)) {
      window_start_ = now;
      window_count_ = 0;
    }
    if (++window_count_ > server_->options.max_control_messages_per_second) {
      Reject(server_->metrics.rejected_protocol, kClosePolicy, "too many control messages");
      return DoRead();
    }
    const nlohmann::json msg = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
    if (msg.is_discarded() || !msg.is_object() || !msg.contains("type") || !msg["type"].is_string()) {
      Reject(server_->metrics.rejected_protocol, kClosePolicy, "expected a JSON object with a string \"type\"");
      return DoRead();
    }
    const std::string type = msg["type"].get<std::string>();
    if (!streaming_) {
      if (type != "hello") {
        Reject(server_->metrics.rejected_protocol, kClosePolicy, "the first message must be {\"type\":\"hello\"}");
      } else if (!msg.contains("protocol") || !msg["protocol"].is_number_integer() ||
                 msg["protocol"].get<int64_t>() != 1) {
        Reject(server_->metrics.rejected_protocol, kClosePolicy, "unsupported protocol: this server speaks 1");
      } else if (!msg.contains("token") || !msg["token"].is_string() ||
                 !ConstantTimeEquals(msg["token"].get<std::string>(), server_->options.token)) {
        Reject(server_->metrics.rejected_token, kClosePolicy, "bad token");
      } else {
        hello_timer_.cancel();
        streaming_ = true;
        ++server_->streaming;
        server_->clients.store(server_->streaming);
        server_->metrics.clients->Increment();
        QueueText(server_->WelcomeJson());
        if (server_->latest) Offer(server_->latest);
      }
      return DoRead();
    }
    if (type == "ping") {
      nlohmann::json pong = {{"type", "pong"}};
      if (msg.contains("t")) pong["t"] = msg["t"];
      QueueText(pong.dump());
    } else {
      nlohmann::json err = {{"type", "error"}, {"message", "unknown control message type '" + type + "'"}};
      QueueText(err.dump());
    }
    DoRead();
  }

  void Reject(prometheus::Counter* counter, uint16_t code, const std::string& reason) {
    ++server_->rejected;
    counter->Increment();
    Close(code, reason);
  }

  void QueueText(std::string text) {
    if (text_queue_.size() >= 32) {  // a client that never reads its replies (the rate limit comes first)
      Reject(server_->metrics.rejected_protocol, kClosePolicy, "control replies not read");
      return;
    }
    text_queue_.push_back(std::move(text));
    MaybeWrite();
  }

  void MaybeWrite() {
    if (writing_) return;
    if (closing_) {
      if (close_sent_) return;
      close_sent_ = true;
      writing_ = true;
      ws_.async_close(close_reason_, [self = shared_from_this()](beast::error_code) { self->writing_ = false; });
      return;
    }
    if (!text_queue_.empty()) {
      // The buffer being written lives in text_in_flight_, which Close() does not clear.
      text_in_flight_ = std::move(text_queue_.front());
      text_queue_.pop_front();
      writing_ = true;
      ws_.text(true);
      ws_.async_write(net::buffer(text_in_flight_), [self = shared_from_this()](beast::error_code ec, size_t) {
        self->writing_ = false;
        if (ec) return self->Fail(ec);
        self->MaybeWrite();
      });
      return;
    }
    if (!pending_) return;
    in_flight_ = std::move(pending_);
    pending_.reset();
    write_started_ = Clock::now();
    writing_ = true;
    ws_.binary(true);
    ws_.async_write(net::buffer(in_flight_->bytes), [self = shared_from_this()](beast::error_code ec, size_t n) {
      self->writing_ = false;
      const FramePtr sent = std::move(self->in_flight_);
      self->in_flight_.reset();
      if (ec) return self->Fail(ec);
      ++self->server_->frames_out;
      self->server_->bytes_sent += n;
      self->server_->metrics.frames_out->Increment();
      self->server_->metrics.bytes_sent->Increment(static_cast<double>(n));
      self->server_->metrics.send_seconds->Observe(
          std::chrono::duration<double>(Clock::now() - sent->published).count());
      self->MaybeWrite();
    });
  }

  void Fail(beast::error_code ec) {
    spdlog::debug("gateway: client write failed: {}", ec.message());
    closing_ = true;
    close_sent_ = true;
    pending_.reset();
    text_queue_.clear();
    hello_timer_.cancel();
  }

  websocket::stream<beast::tcp_stream> ws_;
  net::steady_timer hello_timer_;
  StreamServer::Impl* server_;
  beast::flat_buffer read_buffer_;
  std::deque<std::string> text_queue_;
  std::string text_in_flight_;
  FramePtr in_flight_, pending_;
  Clock::time_point write_started_;
  bool streaming_ = false, writing_ = false, closing_ = false, close_sent_ = false;
  websocket::close_reason close_reason_;
  Clock::time_point window_start_ = Clock::now();
  int window_count_ = 0;
};

// One HTTP connection: static files, /status, /metrics, or the upgrade to /stream.
class HttpSession : public std::enable_shared_from_this<HttpSession> {
 public:
  HttpSession(tcp::socket&& socket, StreamServer::Impl* server) : stream_(std::move(socket)), server_(server) {}

  void Run() { DoRead(); }

 private:
  void DoRead() {
    parser_.emplace();
    parser_->header_limit(static_cast<uint32_t>(server_->options.max_request_header_bytes));
    parser_->body_limit(server_->options.max_inbound_message_bytes);
    stream_.expires_after(server_->options.handshake_timeout);
    http::async_read(stream_, buffer_, *parser_,
                     [self = shared_from_this()](beast::error_code ec, size_t) { self->OnRead(ec); });
  }

  void OnRead(beast::error_code ec) {
    if (ec == http::error::end_of_stream || ec == beast::error::timeout) return DoClose();
    if (ec == http::error::header_limit) return SendError(http::status::request_header_fields_too_large, "headers over the limit", false);
    if (ec == http::error::body_limit) return SendError(http::status::payload_too_large, "body over the limit", false);
    if (ec) return DoClose();
    http::request<http::string_body> req = parser_->release();
    std::string path(req.target());
    if (const size_t q = path.find('?'); q != std::string::npos) path.resize(q);

    if (websocket::is_upgrade(req)) {
      if (path != "/stream") return SendError(http::status::not_found, "the stream is at /stream", false);
      const std::string origin(req[http::field::origin]);
      if (!origin.empty() &&
          std::find(server_->origins.begin(), server_->origins.end(), origin) == server_->origins.end()) {
        ++server_->rejected;
        server_->metrics.rejected_origin->Increment();
        return SendError(http::status::forbidden, "Origin '" + origin + "' is not allowed", false);
      }
      if (static_cast<int>(server_->sessions.size()) >= server_->options.max_clients) {
        ++server_->rejected;
        server_->metrics.rejected_full->Increment();
        return SendError(http::status::service_unavailable, "too many stream clients", false);
      }
      std::make_shared<WsSession>(std::move(stream_), server_)->Start(std::move(req));
      return;
    }
    if (req.method() != http::verb::get && req.method() != http::verb::head)
      return SendError(http::status::method_not_allowed, "only GET and HEAD", req.keep_alive());
    if (path == "/status") return Send(http::status::ok, "application/json", server_->StatusJson(), req);
    if (path == "/metrics")
      return Send(http::status::ok, "text/plain; version=0.0.4", server_->metrics.Serialize(), req);
    ServeFile(path, req);
  }

  void ServeFile(std::string path, const http::request<http::string_body>& req) {
    if (server_->options.web_root.empty()) return SendError(http::status::not_found, "no web root", req.keep_alive());
    if (path.empty() || path[0] != '/' || path.find("..") != std::string::npos || path.find('\0') != std::string::npos ||
        path.find('\\') != std::string::npos)
      return SendError(http::status::bad_request, "bad path", req.keep_alive());
    if (path.back() == '/') path += "index.html";
    std::error_code fec;
    const std::filesystem::path root = std::filesystem::canonical(server_->options.web_root, fec);
    if (fec) return SendError(http::status::not_found, "no web root", req.keep_alive());
    const std::filesystem::path file = std::filesystem::weakly_canonical(root / path.substr(1), fec);
    const std::string rel = file.lexically_relative(root).string();
    if (fec || rel.empty() || rel.rfind("..", 0) == 0 || !std::filesystem::is_regular_file(file, fec))
      return SendError(http::status::not_found, "not found", req.keep_alive());
    std::ifstream in(file, std::ios::binary);
    std::ostringstream body;
    body << in.rdbuf();
    if (!in && !in.eof()) return SendError(http::status::internal_server_error, "read failed", req.keep_alive());
    Send(http::status::ok, ContentType(file), body.str(), req);
  }

  void Send(http::status status, std::string_view type, std::string body, const http::request<http::string_body>& req) {
    auto res = std::make_shared<http::response<http::string_body>>(status, req.version());
    res->set(http::field::server, std::string("holocap/") + kVersion);
    res->set(http::field::content_type, std::string(type));
    res->set(http::field::cache_control, "no-store");
    res->keep_alive(req.keep_alive());
    const bool head = req.method() == http::verb::head;
    res->body() = std::move(body);
    res->prepare_payload();
    if (head) res->body().clear();
    Write(res);
  }

  void SendError(http::status status, const std::string& message, bool keep_alive) {
    auto res = std::make_shared<http::response<http::string_body>>(status, 11);
    res->set(http::field::server, std::string("holocap/") + kVersion);
    res->set(http::field::content_type, "text/plain; charset=utf-8");
    res->keep_alive(keep_alive);
    res->body() = message + "\n";
    res->prepare_payload();
    Write(res);
  }

  void Write(std::shared_ptr<http::response<http::string_body>> res) {
    stream_.expires_after(std::chrono::seconds(30));
    http::async_write(stream_, *res, [self = shared_from_this(), res](beast::error_code ec, size_t) {
      if (ec || !res->keep_alive()) return self->DoClose();
      self->DoRead();
    });
  }

  void DoClose() {
    beast::error_code ec;
    stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
  }

  beast::tcp_stream stream_;
  StreamServer::Impl* server_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
};

}  // namespace

void StreamServer::Impl::DoAccept() {
  acceptor.async_accept([this](beast::error_code ec, tcp::socket socket) {
    if (ec == net::error::operation_aborted || stopped) return;
    if (!ec) {
      // Each mesh is one large write: without TCP_NODELAY its last segment waits for the client's
      // delayed ACK (Nagle), which measured as a p99 of 100 ms on loopback at load 1.
      beast::error_code opt_ec;
      socket.set_option(tcp::no_delay(true), opt_ec);
      std::make_shared<HttpSession>(std::move(socket), this)->Run();
    }
    DoAccept();
  });
}

void StreamServer::Impl::Broadcast(const FramePtr& frame) {
  latest = frame;
  for (const std::shared_ptr<WsSession>& s : LiveSessions()) s->Offer(frame);
}

std::string StreamServer::Impl::WelcomeJson() const {
  nlohmann::json j = {{"type", "welcome"},
                      {"protocol", 1},
                      {"server", std::string("holocap ") + kVersion},
                      {"fps", options.fps},
                      {"units", "m"},
                      {"up", "+Y"},
                      {"handedness", "right"},
                      {"geometry", "draco"},
                      {"texture", "jpeg"},  // per message: texture_bytes > 0 carries an atlas JPEG
                      {"header_bytes", kStreamHeaderBytes},
                      {"max_message_bytes", options.max_inbound_message_bytes},
                      {"idle_timeout_ms", options.idle_timeout.count()}};
  return j.dump();
}

std::string StreamServer::Impl::StatusJson() const {
  nlohmann::json recent_json = nlohmann::json::array();
  uint64_t latest_id = 0;
  {
    std::lock_guard<std::mutex> lock(recent_mutex);
    for (const FramePtr& f : recent) {
      recent_json.push_back({{"frame_id", f->frame_id},
                             {"capture_time_ns", f->capture_time_ns},
                             {"vertices", f->points},
                             {"triangles", f->faces},
                             {"geometry_bytes", f->geometry_bytes},
                             {"texture_bytes", f->texture_bytes}});
      latest_id = f->frame_id;
    }
  }
  nlohmann::json j = {{"format", "holocap-gateway-status"},
                      {"version", 1},
                      {"protocol", 1},
                      {"server", std::string("holocap ") + kVersion},
                      {"fps", options.fps},
                      {"clients", clients.load()},
                      {"max_clients", options.max_clients},
                      {"frames_in", frames_in.load()},
                      {"frames_out", frames_out.load()},
                      {"frames_dropped", frames_dropped.load()},
                      {"bytes_sent", bytes_sent.load()},
                      {"rejected", rejected.load()},
                      {"max_held_frames", max_held.load()},
                      {"latest_frame_id", frames_in.load() ? nlohmann::json(latest_id) : nlohmann::json(nullptr)},
                      {"recent_frames", recent_json}};
  return j.dump();
}

Status StreamServerOptions::Validate() const {
  if (token.empty())
    return InvalidArgumentError("token: empty; pass --token or set HOLOCAP_TOKEN (the stream always needs one)");
  if (!(fps > 0 && fps <= 1000)) return InvalidArgumentError(fmt::format("fps {}: use a value in (0, 1000]", fps));
  if (max_clients < 1) return InvalidArgumentError(fmt::format("max_clients {}: at least 1", max_clients));
  if (max_inbound_message_bytes < 256)
    return InvalidArgumentError(fmt::format("max_inbound_message_bytes {}: at least 256 (the hello must fit)",
                                            max_inbound_message_bytes));
  if (max_request_header_bytes < 1024)
    return InvalidArgumentError(fmt::format("max_request_header_bytes {}: at least 1024", max_request_header_bytes));
  if (handshake_timeout.count() <= 0 || idle_timeout.count() <= 0)
    return InvalidArgumentError("handshake_timeout / idle_timeout: must be positive");
  if (max_control_messages_per_second < 1)
    return InvalidArgumentError("max_control_messages_per_second: at least 1");
  if (slow_client_timeout.count() <= 0) return InvalidArgumentError("slow_client_timeout: must be positive");
  if (!web_root.empty() && !std::filesystem::is_directory(web_root))
    return InvalidArgumentError(fmt::format("web_root '{}': not a directory (the viewer lives in web/)", web_root));
  return OkStatus();
}

namespace {

// Stops the loop once every client has finished its close handshake, or at the deadline.
void PollStop(StreamServer::Impl* impl, std::shared_ptr<net::steady_timer> timer, Clock::time_point deadline) {
  if (impl->sessions.empty() || Clock::now() > deadline) {
    impl->ioc.stop();
    return;
  }
  timer->expires_after(std::chrono::milliseconds(20));
  timer->async_wait([impl, timer, deadline](beast::error_code) { PollStop(impl, timer, deadline); });
}

}  // namespace

StreamServer::StreamServer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

StreamServer::~StreamServer() { Stop(); }

Result<std::unique_ptr<StreamServer>> StreamServer::Start(const StreamServerOptions& options) {
  HOLOCAP_RETURN_IF_ERROR(options.Validate());
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  for (const std::weak_ptr<prometheus::Collectable>& extra : options.extra_metrics) impl->metrics.AddCollectable(extra);
  beast::error_code ec;
  const net::ip::address address = net::ip::make_address(options.bind_address, ec);
  if (ec)
    return InvalidArgumentError(fmt::format("bind_address '{}': not an IP address ({})", options.bind_address,
                                            ec.message()));
  const tcp::endpoint endpoint(address, options.port);
  impl->acceptor.open(endpoint.protocol(), ec);
  if (!ec) impl->acceptor.set_option(net::socket_base::reuse_address(true), ec);
  if (!ec) impl->acceptor.bind(endpoint, ec);
  if (!ec) impl->acceptor.listen(net::socket_base::max_listen_connections, ec);
  if (ec)
    return UnavailableError(fmt::format("cannot listen on {}:{}: {} (port in use? pick another --port, or 0 for any)",
                                        options.bind_address, options.port, ec.message()));
  impl->port = impl->acceptor.local_endpoint().port();
  impl->origins = options.allowed_origins;
  if (impl->origins.empty()) {
    for (const char* host : {"127.0.0.1", "localhost", "[::1]"})
      impl->origins.push_back(fmt::format("http://{}:{}", host, impl->port));
  }
  Impl* raw = impl.get();
  raw->DoAccept();
  raw->thread = std::thread([raw] {
    for (;;) {
      try {
        raw->ioc.run();
        return;
      } catch (const std::exception& e) {
        spdlog::error("gateway: io thread: {} (continuing)", e.what());
      }
    }
  });
  return std::unique_ptr<StreamServer>(new StreamServer(std::move(impl)));
}

uint16_t StreamServer::port() const { return impl_->port; }

uint64_t StreamServer::Publish(const DracoMesh& mesh, uint64_t capture_time_ns) {
  return Publish(mesh, capture_time_ns, impl_->next_frame_id.fetch_add(1));
}

uint64_t StreamServer::Publish(const DracoMesh& mesh, uint64_t capture_time_ns, uint64_t frame_id) {
  return Publish(mesh, std::string_view(), capture_time_ns, frame_id);
}

uint64_t StreamServer::Publish(const DracoMesh& mesh, std::string_view texture_jpeg, uint64_t capture_time_ns,
                               uint64_t frame_id) {
  auto frame = std::make_shared<Frame>();
  frame->frame_id = frame_id;
  for (uint64_t next = impl_->next_frame_id.load(); next < frame_id + 1;)  // monotonic max
    if (impl_->next_frame_id.compare_exchange_weak(next, frame_id + 1)) break;
  frame->capture_time_ns = capture_time_ns;
  frame->points = mesh.points;
  frame->faces = mesh.faces;
  frame->geometry_bytes = static_cast<uint32_t>(mesh.bytes.size());
  StreamHeader h;
  h.frame_id = frame->frame_id;
  h.capture_time_ns = capture_time_ns;
  h.geometry_bytes = frame->geometry_bytes;
  frame->texture_bytes = static_cast<uint32_t>(texture_jpeg.size());
  h.texture_bytes = frame->texture_bytes;
  h.flags = kStreamFlagKeyframe | (mesh.has_colors ? kStreamFlagVertexColor : 0) |
            (mesh.has_normals ? kStreamFlagNormals : 0);
  frame->bytes = EncodeStreamHeader(h);
  frame->bytes += mesh.bytes;
  frame->bytes += texture_jpeg;
  frame->published = Clock::now();
  ++impl_->frames_in;
  impl_->metrics.frames_in->Increment();
  FramePtr shared = frame;
  {
    std::lock_guard<std::mutex> lock(impl_->recent_mutex);
    impl_->recent.push_back(shared);
    if (impl_->recent.size() > Impl::kRecent) impl_->recent.pop_front();
  }
  if (!impl_->stopped) net::post(impl_->ioc, [impl = impl_.get(), shared] { impl->Broadcast(shared); });
  return frame->frame_id;
}

void StreamServer::RecordEncodeSeconds(double seconds) { impl_->metrics.encode_seconds->Observe(seconds); }

StreamServerStats StreamServer::stats() const {
  StreamServerStats s;
  s.frames_in = impl_->frames_in;
  s.frames_out = impl_->frames_out;
  s.frames_dropped = impl_->frames_dropped;
  s.bytes_sent = impl_->bytes_sent;
  s.clients = impl_->clients;
  s.max_held_frames = impl_->max_held;
  s.rejected = impl_->rejected;
  return s;
}

std::string StreamServer::StatusJson() const { return impl_->StatusJson(); }

void StreamServer::Stop() {
  if (!impl_ || impl_->stopped.exchange(true)) return;
  Impl* impl = impl_.get();
  net::post(impl->ioc, [impl] {
    beast::error_code ec;
    impl->acceptor.close(ec);
    for (const std::shared_ptr<WsSession>& s : impl->LiveSessions()) s->Close(kCloseGoingAway, "server shutting down");
  });
  // Wait (up to 1 s) for the clients to answer the close, then stop the loop.
  net::post(impl->ioc, [impl] {
    PollStop(impl, std::make_shared<net::steady_timer>(impl->ioc), Clock::now() + std::chrono::seconds(1));
  });
  if (impl->thread.joinable()) impl->thread.join();
  // The loop is stopped: close what is left, so those peers see the connection end now.
  for (const std::shared_ptr<WsSession>& s : impl->LiveSessions()) s->Abort();
}

uint64_t RealtimeNowNs() {
  return static_cast<uint64_t>(
      std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch()).count());
}

}  // namespace holocap::server
