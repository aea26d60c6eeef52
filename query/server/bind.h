// Binding the server's and the front's HTTP listener, with the error a user
// can act on.
#pragma once

#include <cerrno>
#include <cstring>
#include <string>

#include "engine/base/status.h"

namespace mocapdb::server {

// Binds `http` (a cpp-httplib Server) to host:port, port 0 meaning any free
// port; returns the port bound.
template <typename HttpServer>
Result<int> BindListener(HttpServer& http, const std::string& host, int port) {
  if (port == 0) {
    const int bound = http.bind_to_any_port(host);
    if (bound <= 0) {
      return IoError("could not bind to " + host +
                     " on any port: " + std::strerror(errno));
    }
    return bound;
  }
  if (!http.bind_to_port(host, port)) {
    return IoError("could not bind to " + host + ":" + std::to_string(port) +
                   " (in use, or not an address of this machine)");
  }
  return port;
}

}  // namespace mocapdb::server
