// Helpers for the server's tests: a library of synthetic takes, a server on
// an ephemeral loopback port, an HTTP client, and raw sockets for requests
// no well-behaved client sends.
#pragma once

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>

#include "query/server/server.h"
#include "tests/indexer/library_fixtures.h"
// Last: <resolv.h>, which it includes, defines _res, a name Eigen uses.
#include <httplib.h>

namespace mocapdb::testing_support {

using nlohmann::json;

inline std::unique_ptr<server::Server> StartServer(server::ServerOptions o) {
  o.host = "127.0.0.1";
  o.port = 0;
  if (o.threads == 0) o.threads = 4;
  if (o.poll_s == 1.0) o.poll_s = 0.1;
  auto s = server::Server::Create(o);
  EXPECT_TRUE(s.ok()) << s.status().message();
  if (!s.ok()) return nullptr;
  Status st = (*s)->Start();
  EXPECT_TRUE(st.ok()) << st.message();
  // The load is bounded by the library's size; 120 s is far above it.
  EXPECT_TRUE((*s)->WaitLoaded(120));
  return std::move(s).value();
}

inline std::unique_ptr<httplib::Client> ClientFor(int port) {
  auto c = std::make_unique<httplib::Client>("127.0.0.1", port);
  c->set_connection_timeout(10, 0);
  c->set_read_timeout(60, 0);
  // cpp-httplib writes a POST's headers and body separately: without
  // TCP_NODELAY, Nagle and the server's delayed ACK add 40 ms to each one
  // on a kept-alive connection (browsers set it too).
  c->set_tcp_nodelay(true);
  return c;
}

// The body as JSON (null when it is not JSON).
inline json JsonOf(const httplib::Result& r) {
  if (!r) return json();
  return json::parse(r->body, nullptr, false);
}

// The response is status `status` with the API's error shape and `code`.
inline void ExpectError(const httplib::Result& r, int status,
                        const std::string& code) {
  ASSERT_TRUE(r) << "no response: " << httplib::to_string(r.error());
  EXPECT_EQ(r->status, status) << r->body;
  const json j = JsonOf(r);
  ASSERT_TRUE(j.is_object()) << r->body;
  ASSERT_TRUE(j.contains("error")) << r->body;
  ASSERT_TRUE(j["error"].is_object()) << r->body;
  EXPECT_TRUE(j["error"]["message"].is_string()) << r->body;
  EXPECT_FALSE(j["error"]["message"].get<std::string>().empty()) << r->body;
  if (!code.empty()) {
    EXPECT_EQ(j["error"]["code"], code) << r->body;
  }
  EXPECT_EQ(r->get_header_value("Content-Type"), "application/json");
}

// Sends raw bytes on a new connection and returns whatever comes back
// before the server closes it (or `wait_s` passes).
inline std::string RawExchange(int port, const std::string& bytes,
                               double wait_s = 20, bool half_close = false) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    close(fd);
    return "(connect failed)";
  }
  timeval tv{};
  tv.tv_sec = static_cast<time_t>(wait_s);
  setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  if (!bytes.empty()) {
    (void)send(fd, bytes.data(), bytes.size(), MSG_NOSIGNAL);
  }
  if (half_close) shutdown(fd, SHUT_WR);  // the client gives up sending
  std::string out;
  char buf[4096];
  for (;;) {
    const ssize_t n = recv(fd, buf, sizeof buf, 0);
    if (n <= 0) break;
    out.append(buf, static_cast<std::size_t>(n));
  }
  close(fd);
  return out;
}

}  // namespace mocapdb::testing_support
