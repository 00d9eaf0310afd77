#include "server/server_test_support.h"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>

#include <boost/asio/connect.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <nlohmann/json.hpp>
#include <thread>

#include "server/gateway/stream_header.h"
#include "support/test_env.h"

extern char** environ;

namespace holocap::server::test_support {

namespace beast = boost::beast;
namespace http = beast::http;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using namespace std::chrono_literals;

uint16_t FreePort() {
  net::io_context ioc;
  tcp::acceptor a(ioc, tcp::endpoint(net::ip::make_address("127.0.0.1"), 0));
  return a.local_endpoint().port();
}

std::optional<http::response<http::string_body>> HttpGetResponse(uint16_t port, const std::string& target) {
  net::io_context ioc;
  beast::tcp_stream stream(ioc);
  beast::error_code ec;
  stream.expires_after(2s);
  stream.connect(tcp::endpoint(net::ip::make_address("127.0.0.1"), port), ec);
  if (ec) return std::nullopt;
  http::request<http::empty_body> req(http::verb::get, target, 11);
  req.set(http::field::host, "127.0.0.1");
  req.keep_alive(false);
  http::write(stream, req, ec);
  if (ec) return std::nullopt;
  beast::flat_buffer buffer;
  http::response<http::string_body> res;
  http::read(stream, buffer, res, ec);
  if (ec) return std::nullopt;
  return res;
}

std::string HttpGet(uint16_t port, const std::string& target) {
  const auto res = HttpGetResponse(port, target);
  if (!res || res->result() != http::status::ok) return "";
  return res->body();
}

HolocapProcess::HolocapProcess(const std::vector<std::string>& args, const std::filesystem::path& dir,
                               const std::vector<std::string>& extra_env, const std::string& name)
    : out_(dir / (name + ".out")), err_(dir / (name + ".err")) {
  const std::string bin = (holocap::testing::BinaryDir() / "bin/holocap").string();
  std::vector<std::string> argv_s = {bin};
  argv_s.insert(argv_s.end(), args.begin(), args.end());
  std::vector<std::string> env;
  for (char** e = environ; *e; ++e) env.emplace_back(*e);
  env.insert(env.end(), extra_env.begin(), extra_env.end());
  std::vector<char*> argv, envp;
  for (std::string& a : argv_s) argv.push_back(a.data());
  argv.push_back(nullptr);
  for (std::string& e : env) envp.push_back(e.data());
  envp.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, out_.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_addopen(&fa, 2, err_.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  if (posix_spawn(&pid_, bin.c_str(), &fa, nullptr, argv.data(), envp.data()) != 0) pid_ = 0;
  posix_spawn_file_actions_destroy(&fa);
}

HolocapProcess::~HolocapProcess() {
  if (pid_ > 0 && !exit_status_) {
    kill(pid_, SIGKILL);
    waitpid(pid_, nullptr, 0);
  }
}

bool HolocapProcess::Alive() {
  if (pid_ <= 0 || exit_status_) return false;
  int status = 0;
  if (waitpid(pid_, &status, WNOHANG) == pid_) {
    exit_status_ = status;
    return false;
  }
  return true;
}

std::optional<int> HolocapProcess::Stop(std::chrono::milliseconds limit) {
  if (!Alive()) return exit_status_;
  kill(pid_, SIGTERM);
  const auto deadline = std::chrono::steady_clock::now() + limit;
  while (std::chrono::steady_clock::now() < deadline) {
    if (!Alive()) return exit_status_;
    std::this_thread::sleep_for(10ms);
  }
  return std::nullopt;
}

std::string HolocapProcess::Logs() const {
  return holocap::testing::ReadFile(out_) + holocap::testing::ReadFile(err_);
}

namespace {

std::vector<std::string> SupervisorArgs(const std::filesystem::path& config, const std::vector<std::string>& extra_args,
                                        const std::string& subcommand) {
  std::vector<std::string> args = {subcommand, "--config", config.string()};
  args.insert(args.end(), extra_args.begin(), extra_args.end());
  return args;
}

}  // namespace

SupervisorProcess::SupervisorProcess(const std::filesystem::path& config, const std::filesystem::path& dir,
                                     const std::vector<std::string>& extra_env,
                                     const std::vector<std::string>& extra_args, const std::string& subcommand)
    : HolocapProcess(SupervisorArgs(config, extra_args, subcommand), dir, extra_env) {}

template <class Start>
beast::error_code StreamClient::Run(Start start, std::chrono::milliseconds limit) {
  std::optional<beast::error_code> result;
  start([&result](beast::error_code ec, auto&&...) { result = ec; });
  ioc_.restart();
  ioc_.run_for(limit);
  if (!result) {
    beast::get_lowest_layer(ws_).close();
    ioc_.restart();
    ioc_.run_for(1000ms);
    return net::error::timed_out;
  }
  return *result;
}

beast::error_code StreamClient::Connect(const std::string& origin, size_t receive_buffer,
                                       std::chrono::milliseconds limit) {
  tcp::socket& socket = ws_.next_layer();
  beast::error_code ec;
  socket.open(tcp::v4(), ec);
  if (receive_buffer) socket.set_option(net::socket_base::receive_buffer_size(static_cast<int>(receive_buffer)), ec);
  if (ec) return ec;
  ec = Run([&](auto h) { socket.async_connect(tcp::endpoint(net::ip::make_address("127.0.0.1"), port_), h); }, limit);
  if (ec) return ec;
  if (!origin.empty())
    ws_.set_option(beast::websocket::stream_base::decorator(
        [origin](beast::websocket::request_type& req) { req.set(http::field::origin, origin); }));
  ws_.read_message_max(64 << 20);
  return Run([&](auto h) { ws_.async_handshake(response_, "127.0.0.1", "/stream", h); }, limit);
}

beast::error_code StreamClient::Send(const std::string& message, bool binary) {
  ws_.binary(binary);
  return Run([&](auto h) { ws_.async_write(net::buffer(message), h); }, 5000ms);
}

beast::error_code StreamClient::SendHello(const std::string& token) {
  return Send(nlohmann::json{{"type", "hello"}, {"protocol", 1}, {"token", token}}.dump());
}

beast::error_code StreamClient::ReadMessage(std::string* message, bool* text, std::chrono::milliseconds limit) {
  beast::flat_buffer buffer;
  const beast::error_code ec = Run([&](auto h) { ws_.async_read(buffer, h); }, limit);
  if (!ec) {
    *message = beast::buffers_to_string(buffer.data());
    if (text) *text = ws_.got_text();
  }
  return ec;
}

int StreamClient::ReadUntilClosed() {
  std::string m;
  for (int i = 0; i < 100; ++i) {
    const beast::error_code ec = ReadMessage(&m, nullptr, 5000ms);
    if (ec == beast::websocket::error::closed) return ws_.reason().code;
    if (ec) return 0;
  }
  return 0;
}

bool StreamClient::Join() {
  if (Connect("", 0, 3000ms) || SendHello(token_)) return false;
  std::string welcome;
  bool text = false;
  if (!Read(&welcome, &text) || !text) return false;
  return nlohmann::json::parse(welcome, nullptr, false).value("type", "") == "welcome";
}

bool StreamClient::Read(std::string* message, bool* text) { return !ReadMessage(message, text, read_timeout_); }

std::optional<uint64_t> StreamClient::NextFrameId(std::string* message) {
  for (int i = 0; i < 20; ++i) {
    std::string m;
    bool text = true;
    if (!Read(&m, &text)) return std::nullopt;
    if (text) continue;
    Result<StreamHeader> h = DecodeStreamHeader(m);
    if (!h.ok()) return std::nullopt;
    if (message) *message = std::move(m);
    return h->frame_id;
  }
  return std::nullopt;
}

}  // namespace holocap::server::test_support
