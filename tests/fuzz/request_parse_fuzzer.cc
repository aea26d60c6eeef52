// libFuzzer target for the server's request parsers (request_parse.h): any
// bytes, as a JSON body, as URL parameters with a BVH body (and the front's
// conversion of them to JSON), or as single values (and base64), must give a
// value or an error, never a crash, hang or sanitizer report; an accepted query
// body must hold what the parser promises (k in range, the range ordered, text
// within its bounds and UTF-8).
#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <string_view>

#include "query/server/request_parse.h"

namespace {

using mocapdb::server::QueryBody;
using mocapdb::server::QueryLimits;

void CheckBody(const QueryBody& b, const QueryLimits& limits) {
  const auto& r = b.request;
  if (r.k < 1 || r.k > limits.max_k) __builtin_trap();
  if (r.take.empty() == b.bvh.empty()) __builtin_trap();
  const double start = r.start ? r.start->value : 0;
  if (r.end && !(r.end->value > start)) __builtin_trap();
  if (r.end && r.end->value - start > limits.max_clip_s) __builtin_trap();
  for (const std::string* t : {&r.take, &r.session, &r.label}) {
    if (t->size() > limits.max_text) __builtin_trap();
    if (!mocapdb::server::IsValidUtf8(*t)) __builtin_trap();
  }
}

// "k=v&k=v" into the multimap a server hands over (no percent-decoding:
// the bytes reach the parser as they are).
std::multimap<std::string, std::string> Params(std::string_view text) {
  std::multimap<std::string, std::string> out;
  while (!text.empty() && out.size() < 64) {
    const std::size_t amp = text.find('&');
    const std::string_view pair = text.substr(0, amp);
    const std::size_t eq = pair.find('=');
    out.emplace(std::string(pair.substr(0, eq)),
                eq == std::string_view::npos
                    ? std::string()
                    : std::string(pair.substr(eq + 1)));
    if (amp == std::string_view::npos) break;
    text.remove_prefix(amp + 1);
  }
  return out;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data,
                                      std::size_t size) {
  if (size == 0) return 0;
  const std::string_view text(reinterpret_cast<const char*>(data) + 1,
                              size - 1);
  QueryLimits limits;
  namespace s = mocapdb::server;
  switch (data[0] % 4) {
    case 0: {
      auto b = s::ParseQueryJsonText(text, limits);
      if (b.ok()) CheckBody(*b, limits);
      break;
    }
    case 1: {
      const auto params = Params(text);
      auto b = s::ParseQueryParams(params, "HIERARCHY", limits);
      if (b.ok()) CheckBody(*b, limits);
      // The front's conversion: accepted exactly when the upload is, into
      // a JSON body that asks the same.
      auto j = s::UploadAsQueryJson(params, "HIERARCHY", true, limits);
      if (j.ok() != b.ok()) __builtin_trap();
      if (j.ok()) {
        auto again = s::ParseQueryJson(*j, limits);
        if (!again.ok() || again->request.k != b->request.k ||
            again->bvh != b->bvh || again->clip != b->clip ||
            again->request.mirror != b->request.mirror)
          __builtin_trap();
      }
      break;
    }
    case 2: {
      if (auto v = s::ParseId(text, "id"); v.ok() && *v < 0) __builtin_trap();
      if (auto v = s::ParseInteger(text, "n", -5, 500);
          v.ok() && (*v < -5 || *v > 500))
        __builtin_trap();
      if (auto v = s::ParseNumber(text, "x", 0, 1e7);
          v.ok() && !(*v >= 0 && *v <= 1e7))
        __builtin_trap();
      (void)s::ParseFlag(text, "f");
      (void)s::IsValidUtf8(text);
      if (*s::Base64Decode(s::Base64Encode(text), "b") != text)
        __builtin_trap();
      if (auto d = s::Base64Decode(text, "b");
          d.ok() && d->size() > text.size())
        __builtin_trap();
      break;
    }
    case 3: {
      // The shape check never lets through what the parser then refuses
      // for depth: an accepted text parses, or fails as bad JSON. (The
      // message's start is matched: a parse error may quote the text.)
      if (s::CheckJsonShape(text, 32, 1000).ok()) {
        auto b = s::ParseQueryJsonText(text, limits);
        if (!b.ok() &&
            b.status().message().rfind("the JSON body nests deeper", 0) == 0)
          __builtin_trap();
      }
      break;
    }
  }
  return 0;
}
