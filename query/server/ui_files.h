// The browser UI's compiled-in files (query/web_assets.h) over HTTP, for
// `mocapdb serve` and `mocapdb front` alike.
#pragma once

#include <string>

#include "query/web_assets.h"

namespace mocapdb::server {

enum class UiFile { kServed, kNotFound, kNotGet };

// The UI file a path names ("/" is index.html, "/app.js" app.js; only those
// files, by exact name), or null.
inline const WebAsset* UiAsset(const std::string& path) {
  if (path.empty() || path[0] != '/') return nullptr;
  return FindWebAsset(path == "/" ? std::string("index.html") : path.substr(1));
}

// Answers `req` with the UI file its path names (UiAsset) and the UI's
// headers. On
// kNotFound and kNotGet nothing is set: the caller answers in its error
// shape. Request/Response are cpp-httplib's (a template keeps httplib.h out
// of this header).
template <typename Request, typename Response>
UiFile ServeUiFile(const Request& req, Response& res) {
  const WebAsset* asset = UiAsset(req.path);
  if (asset == nullptr) return UiFile::kNotFound;
  if (req.method != "GET" && req.method != "HEAD") return UiFile::kNotGet;
  res.set_header("X-Content-Type-Options", "nosniff");
  res.set_header("Referrer-Policy", "no-referrer");
  res.set_header("Cache-Control", "no-cache");
  res.set_header("Content-Security-Policy",
                 "default-src 'self'; img-src 'self' data: blob:; "
                 "style-src 'self'; script-src 'self'; connect-src 'self'; "
                 "frame-ancestors 'none'");
  res.set_content(std::string(asset->body), asset->content_type);
  return UiFile::kServed;
}

}  // namespace mocapdb::server
