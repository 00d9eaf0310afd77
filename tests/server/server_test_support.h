// Helpers for the server tests that run `holocap` as a process and talk to its gateway: a free
// loopback port, a plain HTTP GET, the spawned holocap process (supervise, serve) with its
// stdout/stderr in files, and a /stream client whose every operation has a time limit.
//
// Example usage:
//   const uint16_t port = FreePort();
//   SupervisorProcess sup(dir / "serve.yaml", dir.path());   // holocap supervise --config
//   StreamClient client(port, kToken);
//   ASSERT_TRUE(client.Join()) << sup.Logs();
//   std::optional<uint64_t> id = client.NextFrameId();
#pragma once

#include <sys/types.h>

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core/error.hpp>
#include <boost/beast/http/message.hpp>
#include <boost/beast/http/string_body.hpp>
#include <boost/beast/websocket/stream.hpp>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

namespace holocap::server::test_support {

// A TCP port on 127.0.0.1 that was free a moment ago.
uint16_t FreePort();

// GET `target` on 127.0.0.1:port with a 2 s limit: the body of a 200 response, or "".
std::string HttpGet(uint16_t port, const std::string& target);
// The same GET's whole response (status, headers, body); nullopt when it could not be read.
std::optional<boost::beast::http::response<boost::beast::http::string_body>> HttpGetResponse(uint16_t port,
                                                                                             const std::string& target);

// `holocap <args...>` (build tree's bin/holocap) with stdout and stderr in <dir>/<name>.out|.err
// and `extra_env` ("KEY=value") added to this process's environment. The destructor SIGKILLs it if
// it still runs (a failed test; its children get SIGTERM by PDEATHSIG).
class HolocapProcess {
 public:
  HolocapProcess(const std::vector<std::string>& args, const std::filesystem::path& dir,
                 const std::vector<std::string>& extra_env = {}, const std::string& name = "supervisor");
  ~HolocapProcess();
  HolocapProcess(const HolocapProcess&) = delete;
  HolocapProcess& operator=(const HolocapProcess&) = delete;

  pid_t pid() const { return pid_; }
  bool Alive();
  // SIGTERM, then the wait status (nullopt if it did not exit within `limit`).
  std::optional<int> Stop(std::chrono::milliseconds limit = std::chrono::milliseconds(10000));
  std::string Logs() const;

 private:
  std::filesystem::path out_, err_;
  pid_t pid_ = 0;
  std::optional<int> exit_status_;
};

// `holocap <subcommand> --config FILE [extra_args...]`: the supervisor, or `serve` with a config.
class SupervisorProcess : public HolocapProcess {
 public:
  SupervisorProcess(const std::filesystem::path& config, const std::filesystem::path& dir,
                    const std::vector<std::string>& extra_env = {}, const std::vector<std::string>& extra_args = {},
                    const std::string& subcommand = "supervise");
};

// A /stream client on 127.0.0.1:port (docs/stream-protocol.md). Every operation runs on the
// client's own io_context with a time limit, so a server bug fails a test instead of hanging it.
class StreamClient {
 public:
  StreamClient(uint16_t port, std::string token) : port_(port), token_(std::move(token)), ws_(ioc_) {}

  // How long one Read waits (5 s by default; a Pipeline warming up on PoCL wants minutes).
  void set_read_timeout(std::chrono::milliseconds t) { read_timeout_ = t; }

  // Connect, upgrade, hello with the token, welcome. False on any error or timeout.
  bool Join();
  // The next message; false on error or timeout.
  bool Read(std::string* message, bool* text);
  // The next mesh message's frame id (text messages skipped), or nullopt on error/timeout;
  // `message` receives the whole HCM1 message.
  std::optional<uint64_t> NextFrameId(std::string* message = nullptr);

  // The steps, for the tests of hostile clients. TCP connect and the WebSocket upgrade, with
  // `origin` as the Origin header when it is set and a `receive_buffer`-byte socket buffer when it
  // is non-zero; response() is the server's HTTP answer.
  boost::beast::error_code Connect(const std::string& origin = "", size_t receive_buffer = 0,
                                   std::chrono::milliseconds limit = std::chrono::milliseconds(5000));
  boost::beast::error_code Send(const std::string& message, bool binary = false);
  boost::beast::error_code SendHello(const std::string& token);
  boost::beast::error_code ReadMessage(std::string* message, bool* text, std::chrono::milliseconds limit);
  // The close code once the server closes (0 if it did not within 100 reads).
  int ReadUntilClosed();
  const boost::beast::websocket::response_type& response() const { return response_; }
  boost::asio::ip::tcp::socket& socket() { return ws_.next_layer(); }

 private:
  template <class Start>
  boost::beast::error_code Run(Start start, std::chrono::milliseconds limit);

  uint16_t port_;
  std::string token_;
  std::chrono::milliseconds read_timeout_{5000};
  boost::asio::io_context ioc_;
  boost::beast::websocket::stream<boost::asio::ip::tcp::socket> ws_;
  boost::beast::websocket::response_type response_;
};

}  // namespace holocap::server::test_support
