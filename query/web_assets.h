// The browser UI (web/*.html, *.css, *.js), compiled into the binary by
// cmake/embed_web.cmake. `mocapdb serve` serves the files at /; the offline
// page of `browse --html` is the UI's take page with its data inlined.
#pragma once

#include <string>
#include <string_view>

namespace mocapdb {

struct WebAsset {
  const char* name;          // file name under web/, e.g. "app.js"
  const char* content_type;  // for the HTTP response
  std::string_view body;
};

// The embedded file with this name, or null.
const WebAsset* FindWebAsset(std::string_view name);
int NumWebAssets();
const WebAsset& WebAssetAt(int i);

// index.html with app.css and app.js inlined and `data_json` (the take,
// its motion and key-frames, as the API's routes give them) set as
// window.MOCAPDB_OFFLINE before the app starts: one self-contained file.
std::string OfflineTakePage(std::string_view data_json);

// Text made safe inside an HTML <script>: '<' becomes \u003c. Only for JSON,
// where '<' can only occur inside strings.
std::string JsonForScript(std::string_view json);

}  // namespace mocapdb
