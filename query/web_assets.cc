#include "query/web_assets.h"

#include <cstring>

namespace mocapdb {

extern const WebAsset kWebAssets[];
extern const int kNumWebAssets;

const WebAsset* FindWebAsset(std::string_view name) {
  for (int i = 0; i < kNumWebAssets; ++i) {
    if (name == kWebAssets[i].name) return &kWebAssets[i];
  }
  return nullptr;
}

int NumWebAssets() { return kNumWebAssets; }
const WebAsset& WebAssetAt(int i) { return kWebAssets[i]; }

std::string JsonForScript(std::string_view json) {
  std::string out;
  out.reserve(json.size());
  for (char c : json) {
    if (c == '<') {
      out += "\\u003c";
    } else {
      out += c;
    }
  }
  return out;
}

namespace {

// Replaces the one occurrence of `what` in *page by `with`.
void ReplaceOnce(std::string* page, std::string_view what,
                 const std::string& with) {
  const std::size_t at = page->find(what);
  if (at != std::string::npos) page->replace(at, what.size(), with);
}

// Inlined text must not end the <style>/<script> element early.
std::string Inlinable(std::string_view text, std::string_view tag) {
  std::string out(text);
  const std::string close = "</" + std::string(tag);
  for (std::size_t at = out.find(close); at != std::string::npos;
       at = out.find(close, at + 2)) {
    out.replace(at, 2, "<\\/");
  }
  return out;
}

}  // namespace

std::string OfflineTakePage(std::string_view data_json) {
  const WebAsset* html = FindWebAsset("index.html");
  const WebAsset* css = FindWebAsset("app.css");
  const WebAsset* js = FindWebAsset("app.js");
  if (html == nullptr || css == nullptr || js == nullptr) return "";
  std::string page(html->body);
  ReplaceOnce(&page, "<link rel=\"icon\" href=\"data:,\">\n", "");
  ReplaceOnce(&page, "<link rel=\"stylesheet\" href=\"app.css\">",
              "<style>\n" + Inlinable(css->body, "style") + "</style>");
  ReplaceOnce(&page, "<script src=\"app.js\"></script>",
              "<script>window.MOCAPDB_OFFLINE = " + JsonForScript(data_json) +
                  ";</script>\n<script>\n" + Inlinable(js->body, "script") +
                  "</script>");
  return page;
}

}  // namespace mocapdb
