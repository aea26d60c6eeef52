// Validation of request values for the HTTP API: ids, times, counts, flags,
// UTF-8, and the body of POST /v1/query. Pure functions, so tests can call
// them without a server. Every error is InvalidArgument with a message that
// names the value and what it must be.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>

#include "engine/base/status.h"
#include "engine/io/motion_file.h"
#include "query/search_query.h"

namespace mocapdb::server {

bool IsValidUtf8(std::string_view text);

// A take id in a path: 1 to 18 decimal digits, no sign or spaces.
Result<std::int64_t> ParseId(std::string_view text, std::string_view what);
// A whole number in [lo, hi].
Result<std::int64_t> ParseInteger(std::string_view text, std::string_view what,
                                  std::int64_t lo, std::int64_t hi);
// A finite decimal number in [lo, hi].
Result<double> ParseNumber(std::string_view text, std::string_view what,
                           double lo, double hi);
// true/false/1/0/yes/no (and the empty value of "?mirror" alone: true).
Result<bool> ParseFlag(std::string_view text, std::string_view what);

struct QueryLimits {
  int max_k = 100;
  double max_clip_s = 120;      // the queried range, seconds
  std::size_t max_text = 1024;  // take refs, session and label filters
  // A JSON body: its nesting (a query body is 1 deep) and its values (a
  // body has a dozen fields), checked before a parser allocates for them.
  int max_json_depth = 32;
  std::size_t max_json_values = 1000;
};

// A number as a person writes it: whole numbers below 1e15 in full, others
// in 6 significant digits ("-1e+300", "0.5", "1000000000").
std::string HumanNumber(double v);

// Fails when the JSON text nests deeper than max_depth or holds more than
// max_values values; strings are skipped, nothing is parsed or allocated.
Status CheckJsonShape(std::string_view text, int max_depth,
                      std::size_t max_values);

// The media type of a Content-Type header: lowercase, parameters dropped.
std::string MediaType(const std::string& header);

// Whether a media type (MediaType's) is a motion file upload, and the
// format it names (`format` stays empty when the bytes must tell:
// application/octet-stream, text/plain).
bool IsUploadType(const std::string& media_type,
                  std::optional<MotionFormat>* format);

// RFC 4648 base64 with padding. Decode refuses any other character, a
// length that is not a multiple of 4 and misplaced padding, naming `what`
// and the offset.
std::string Base64Encode(std::string_view bytes);
Result<std::string> Base64Decode(std::string_view text, std::string_view what);

// What a POST /v1/query asks for, before the clip is loaded.
struct QueryBody {
  QueryRequest request;  // take, start, end, k, spaces, filters, mirror
  // An uploaded file's bytes: BVH, FBX or glTF (request.take is then empty).
  std::string bvh;
  std::string name = "upload.bvh";  // the upload's name in messages
  std::string clip;  // the upload's clip (name or index), when it has several
  // "file_base64": the bytes tell their format (as an octet-stream upload);
  // else a JSON "bvh" or a BVH body is read as BVH.
  bool format_from_bytes = false;
  bool return_clip = false;  // add the clip's motion for a player
};

// The body as JSON: {"take": id or "session/name" | "bvh": "HIERARCHY..." |
// "file_base64": any motion file's bytes, "clip",
// "start_s", "end_s", "k", "space": "latent"|"codes"|"both", "mirror",
// "session", "label", "exclude_take", "refine", "name", "return_clip"}. Unknown
// fields are an error that lists the known ones.
Result<QueryBody> ParseQueryJson(const nlohmann::json& body,
                                 const QueryLimits& limits);
// The same from the body's text: its shape first (CheckJsonShape), then the
// parse. Text that is not JSON (bad syntax, invalid UTF-8, a number past a
// double's range such as 1e400) is kParseError; anything else wrong is
// kInvalidArgument. Never throws.
Result<QueryBody> ParseQueryJsonText(std::string_view text,
                                     const QueryLimits& limits);
// A raw BVH body: the same fields (but take and bvh) as URL parameters.
Result<QueryBody> ParseQueryParams(
    const std::multimap<std::string, std::string>& params, std::string bvh,
    const QueryLimits& limits);

// An uploaded file's query (its URL parameters and bytes) as the JSON body
// that asks the same: each parameter typed as its field, the bytes as "bvh"
// when `bvh_text` (a BVH media type) and they are UTF-8, else as
// "file_base64". Fails as ParseQueryParams does.
Result<nlohmann::json> UploadAsQueryJson(
    const std::multimap<std::string, std::string>& params,
    std::string_view bytes, bool bvh_text, const QueryLimits& limits);

}  // namespace mocapdb::server
