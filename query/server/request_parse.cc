#include "query/server/request_parse.h"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <vector>

namespace mocapdb::server {

using nlohmann::json;

bool IsValidUtf8(std::string_view s) {
  std::size_t i = 0;
  while (i < s.size()) {
    const unsigned char c = static_cast<unsigned char>(s[i]);
    int n = 0;
    std::uint32_t cp = 0;
    if (c < 0x80) {
      ++i;
      continue;
    } else if ((c & 0xE0) == 0xC0) {
      n = 1, cp = c & 0x1F;
    } else if ((c & 0xF0) == 0xE0) {
      n = 2, cp = c & 0x0F;
    } else if ((c & 0xF8) == 0xF0) {
      n = 3, cp = c & 0x07;
    } else {
      return false;
    }
    for (int k = 1; k <= n; ++k) {
      if (i + k >= s.size()) return false;
      const unsigned char d = static_cast<unsigned char>(s[i + k]);
      if ((d & 0xC0) != 0x80) return false;
      cp = (cp << 6) | (d & 0x3F);
    }
    // Overlong forms, surrogates and values past U+10FFFF.
    if ((n == 1 && cp < 0x80) || (n == 2 && cp < 0x800) ||
        (n == 3 && cp < 0x10000) || cp > 0x10FFFF ||
        (cp >= 0xD800 && cp <= 0xDFFF)) {
      return false;
    }
    i += n + 1;
  }
  return true;
}

std::string MediaType(const std::string& header) {
  std::string t = header.substr(0, header.find(';'));
  t.erase(std::remove_if(t.begin(), t.end(),
                         [](unsigned char c) { return std::isspace(c); }),
          t.end());
  for (char& c : t) c = static_cast<char>(std::tolower(c));
  return t;
}

bool IsUploadType(const std::string& media_type,
                  std::optional<MotionFormat>* format) {
  format->reset();
  if (media_type == "application/x-bvh") {
    *format = MotionFormat::kBvh;
  } else if (media_type == "model/gltf-binary" ||
             media_type == "model/gltf+json") {
    *format = MotionFormat::kGltf;
  } else if (media_type != "application/octet-stream" &&
             media_type != "text/plain") {
    return false;
  }
  return true;
}

namespace {
constexpr char kBase64[] =
    "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
}  // namespace

std::string Base64Encode(std::string_view bytes) {
  std::string out;
  out.reserve((bytes.size() + 2) / 3 * 4);
  for (std::size_t i = 0; i < bytes.size(); i += 3) {
    const std::size_t n = std::min<std::size_t>(3, bytes.size() - i);
    std::uint32_t v = 0;
    for (std::size_t k = 0; k < 3; ++k) {
      v = (v << 8) | (k < n ? static_cast<unsigned char>(bytes[i + k]) : 0u);
    }
    for (std::size_t k = 0; k < 4; ++k)
      out += k <= n ? kBase64[(v >> (18 - 6 * k)) & 63] : '=';
  }
  return out;
}

Result<std::string> Base64Decode(std::string_view text, std::string_view what) {
  if (text.size() % 4 != 0) {
    return InvalidArgument(std::string(what) + " is not base64: its length (" +
                           std::to_string(text.size()) +
                           ") is not a multiple of 4");
  }
  std::string out;
  out.reserve(text.size() / 4 * 3);
  for (std::size_t i = 0; i < text.size(); i += 4) {
    std::uint32_t v = 0;
    int pad = 0;
    for (std::size_t k = 0; k < 4; ++k) {
      const char c = text[i + k];
      const char* at = c == '\0' ? nullptr : std::strchr(kBase64, c);
      // '=' only as the last one or two characters of the text.
      if (c == '=' && i + 4 == text.size() && k >= 2 &&
          (k == 3 || text[i + 3] == '=')) {
        ++pad;
        v <<= 6;
        continue;
      }
      if (at == nullptr || pad > 0) {
        return InvalidArgument(std::string(what) +
                               " is not base64: a character that is not "
                               "A-Z, a-z, 0-9, + or / at offset " +
                               std::to_string(i + k));
      }
      v = (v << 6) | static_cast<std::uint32_t>(at - kBase64);
    }
    out += static_cast<char>((v >> 16) & 0xFF);
    if (pad < 2) out += static_cast<char>((v >> 8) & 0xFF);
    if (pad < 1) out += static_cast<char>(v & 0xFF);
  }
  return out;
}

std::string HumanNumber(double v) {
  if (std::isnan(v)) return "NaN";
  if (std::isinf(v)) return v > 0 ? "infinity" : "-infinity";
  char b[64];
  if (v == std::floor(v) && std::fabs(v) < 1e15) {
    std::snprintf(b, sizeof b, "%.0f", v);
  } else {
    std::snprintf(b, sizeof b, "%.6g", v);
  }
  return b;
}

Status CheckJsonShape(std::string_view text, int max_depth,
                      std::size_t max_values) {
  int depth = 0;
  std::size_t values = 0;
  bool in_string = false, escaped = false, in_scalar = false;
  const auto too_many = [&] {
    return InvalidArgument("the JSON body holds more than " +
                           std::to_string(max_values) +
                           " values; a query body is one object of fields");
  };
  for (const char c : text) {
    if (in_string) {
      if (escaped) {
        escaped = false;
      } else if (c == '\\') {
        escaped = true;
      } else if (c == '"') {
        in_string = false;
      }
      continue;
    }
    switch (c) {
      case ' ':
      case '\t':
      case '\n':
      case '\r':
      case ',':
      case ':':
        in_scalar = false;
        break;
      case ']':
      case '}':
        in_scalar = false;
        --depth;
        break;
      case '"':
      case '[':
      case '{':
        in_scalar = false;
        if (++values > max_values) return too_many();
        if (c == '"') {
          in_string = true;
        } else if (++depth > max_depth) {
          return InvalidArgument("the JSON body nests deeper than " +
                                 std::to_string(max_depth) +
                                 " levels; a query body is one object of "
                                 "fields");
        }
        break;
      default:  // a byte of a number, true, false or null
        if (!in_scalar && ++values > max_values) return too_many();
        in_scalar = true;
    }
  }
  return Status::Ok();
}

namespace {

std::string Quoted(std::string_view text) {
  std::string shown(text.substr(0, 40));
  if (!IsValidUtf8(shown)) shown = "(not UTF-8)";
  return "'" + shown + (text.size() > 40 ? "...'" : "'");
}

}  // namespace

Result<std::int64_t> ParseId(std::string_view text, std::string_view what) {
  if (text.empty() || text.size() > 18) {
    return InvalidArgument(std::string(what) +
                           " must be a take id (1 to 18 "
                           "digits), not " +
                           Quoted(text));
  }
  for (char c : text) {
    if (c < '0' || c > '9') {
      return InvalidArgument(std::string(what) +
                             " must be a take id (digits "
                             "only), not " +
                             Quoted(text));
    }
  }
  std::int64_t v = 0;
  std::from_chars(text.data(), text.data() + text.size(), v);
  return v;
}

Result<std::int64_t> ParseInteger(std::string_view text, std::string_view what,
                                  std::int64_t lo, std::int64_t hi) {
  std::int64_t v = 0;
  const auto [end, ec] =
      std::from_chars(text.data(), text.data() + text.size(), v);
  if (text.empty() || ec != std::errc() || end != text.data() + text.size() ||
      v < lo || v > hi) {
    return InvalidArgument(std::string(what) + " must be a whole number from " +
                           std::to_string(lo) + " to " + std::to_string(hi) +
                           ", not " + Quoted(text));
  }
  return v;
}

Result<double> ParseNumber(std::string_view text, std::string_view what,
                           double lo, double hi) {
  double v = 0;
  const auto [end, ec] =
      std::from_chars(text.data(), text.data() + text.size(), v);
  if (text.empty() || ec != std::errc() || end != text.data() + text.size() ||
      !std::isfinite(v) || v < lo || v > hi) {
    return InvalidArgument(std::string(what) + " must be a number from " +
                           HumanNumber(lo) + " to " + HumanNumber(hi) +
                           ", not " + Quoted(text));
  }
  return v;
}

Result<bool> ParseFlag(std::string_view text, std::string_view what) {
  if (text.empty() || text == "true" || text == "1" || text == "yes")
    return true;
  if (text == "false" || text == "0" || text == "no") return false;
  return InvalidArgument(std::string(what) + " must be true or false, not " +
                         Quoted(text));
}

namespace {

// One field of a query body: its name, what it holds, and where it goes.
// A field of QueryRequest that the API should offer is one more row here.
enum class Kind { kText, kNumber, kInteger, kFlag, kTake };
struct Value {
  std::string text;
  double number = 0;
  bool flag = false;
};
struct Field {
  const char* name;
  Kind kind;
  bool in_params;  // may come as a URL parameter with a raw BVH body
  std::function<Status(const Value&, QueryBody*)> set;
};

Status CheckText(const std::string& name, const std::string& v,
                 const QueryLimits& limits) {
  if (v.size() > limits.max_text) {
    return InvalidArgument("\"" + name + "\" is longer than " +
                           std::to_string(limits.max_text) + " bytes");
  }
  if (!IsValidUtf8(v)) {
    return InvalidArgument("\"" + name + "\" is not valid UTF-8");
  }
  return Status::Ok();
}

Status BvhAndFileError() {
  return InvalidArgument(
      "give the clip once: \"bvh\" (BVH text) or \"file_base64\" (any "
      "motion file), not both");
}

std::vector<Field> Fields(const QueryLimits& limits) {
  return {
      {"take", Kind::kTake, false,
       [](const Value& v, QueryBody* b) {
         b->request.take = v.text;
         return Status::Ok();
       }},
      {"bvh", Kind::kText, false,
       [](const Value& v, QueryBody* b) {
         if (b->format_from_bytes) return BvhAndFileError();
         b->bvh = v.text;
         return Status::Ok();
       }},
      {"file_base64", Kind::kText, false,
       [](const Value& v, QueryBody* b) {
         if (!b->bvh.empty()) return BvhAndFileError();
         Result<std::string> bytes = Base64Decode(v.text, "\"file_base64\"");
         if (!bytes.ok()) return bytes.status();
         if (bytes->empty())
           return InvalidArgument("\"file_base64\" must not be empty");
         b->bvh = std::move(*bytes);
         b->format_from_bytes = true;
         return Status::Ok();
       }},
      {"clip", Kind::kText, true,
       [](const Value& v, QueryBody* b) {
         b->clip = v.text;
         return Status::Ok();
       }},
      {"name", Kind::kText, true,
       [](const Value& v, QueryBody* b) {
         if (!v.text.empty()) b->name = v.text;
         return Status::Ok();
       }},
      {"start_s", Kind::kNumber, true,
       [](const Value& v, QueryBody* b) {
         b->request.start = ClipTime{v.number, false};
         return Status::Ok();
       }},
      {"end_s", Kind::kNumber, true,
       [](const Value& v, QueryBody* b) {
         b->request.end = ClipTime{v.number, false};
         return Status::Ok();
       }},
      {"k", Kind::kInteger, true,
       [limits](const Value& v, QueryBody* b) {
         if (v.number < 1 || v.number > limits.max_k) {
           return InvalidArgument("\"k\" must be from 1 to " +
                                  std::to_string(limits.max_k) + " (got " +
                                  HumanNumber(v.number) + ")");
         }
         b->request.k = static_cast<int>(v.number);
         return Status::Ok();
       }},
      {"space", Kind::kText, true,
       [](const Value& v, QueryBody* b) {
         if (v.text == "both") {
           b->request.spaces = {search::Space::kLatent, search::Space::kCodes};
         } else if (v.text == "latent" || v.text == "codes") {
           b->request.spaces = {v.text == "latent" ? search::Space::kLatent
                                                   : search::Space::kCodes};
         } else {
           return InvalidArgument(
               "\"space\" must be \"latent\", \"codes\" or \"both\", not " +
               Quoted(v.text));
         }
         return Status::Ok();
       }},
      {"match", Kind::kText, true,
       [](const Value& v, QueryBody* b) {
         if (v.text != "part" && v.text != "whole") {
           return InvalidArgument(
               "\"match\" must be \"part\" or \"whole\", not " +
               Quoted(v.text));
         }
         b->request.match =
             v.text == "whole" ? MatchMode::kWhole : MatchMode::kPart;
         return Status::Ok();
       }},
      {"mirror", Kind::kFlag, true,
       [](const Value& v, QueryBody* b) {
         b->request.mirror = v.flag;
         return Status::Ok();
       }},
      {"exclude_take", Kind::kFlag, true,
       [](const Value& v, QueryBody* b) {
         b->request.exclude_take = v.flag;
         return Status::Ok();
       }},
      {"session", Kind::kText, true,
       [](const Value& v, QueryBody* b) {
         b->request.session = v.text;
         return Status::Ok();
       }},
      {"label", Kind::kText, true,
       [](const Value& v, QueryBody* b) {
         b->request.label = v.text;
         return Status::Ok();
       }},
      {"refine", Kind::kFlag, true,
       [](const Value& v, QueryBody* b) {
         b->request.refine = v.flag;
         return Status::Ok();
       }},
      {"return_clip", Kind::kFlag, true,
       [](const Value& v, QueryBody* b) {
         b->return_clip = v.flag;
         return Status::Ok();
       }},
  };
}

std::string KnownFields(const std::vector<Field>& fields, bool params) {
  std::string s;
  for (const Field& f : fields) {
    if (params && !f.in_params) continue;
    if (!s.empty()) s += ", ";
    s += f.name;
  }
  return s;
}

// The range and the clip, once every field is in.
Status CheckBody(const QueryBody& b, const QueryLimits& limits) {
  if (b.request.take.empty() == b.bvh.empty()) {
    return InvalidArgument(
        "give one clip: \"take\" (a take id or \"session/name\") with "
        "\"start_s\" and \"end_s\", or an uploaded file (\"bvh\", "
        "\"file_base64\", or the file itself as the body with Content-Type "
        "application/x-bvh or application/octet-stream)");
  }
  const double start = b.request.start ? b.request.start->value : 0;
  if (b.request.end && b.request.end->value <= start) {
    return InvalidArgument("\"end_s\" (" + HumanNumber(b.request.end->value) +
                           ") must be after \"start_s\" (" +
                           HumanNumber(start) + ")");
  }
  if (b.request.end && b.request.end->value - start > limits.max_clip_s) {
    return InvalidArgument("the range is " +
                           HumanNumber(b.request.end->value - start) +
                           " s long; a query may be at most " +
                           HumanNumber(limits.max_clip_s) + " s");
  }
  return Status::Ok();
}

constexpr double kMaxSeconds = 1e7;

Status CheckNumber(const char* name, double v) {
  if (!std::isfinite(v) || v < 0 || v > kMaxSeconds) {
    return InvalidArgument(
        std::string("\"") + name + "\" must be a number of seconds from 0 to " +
        HumanNumber(kMaxSeconds) + " (got " + HumanNumber(v) + ")");
  }
  return Status::Ok();
}

}  // namespace

Result<QueryBody> ParseQueryJson(const json& body, const QueryLimits& limits) {
  if (!body.is_object()) {
    return InvalidArgument(
        "the body must be a JSON object, like "
        "{\"take\": 12, \"start_s\": 1, \"end_s\": 5}");
  }
  const std::vector<Field> fields = Fields(limits);
  QueryBody out;
  for (const auto& [key, value] : body.items()) {
    const Field* field = nullptr;
    for (const Field& f : fields) {
      if (key == f.name) field = &f;
    }
    if (field == nullptr) {
      return InvalidArgument("unknown field " + Quoted(key) +
                             "; the fields are " + KnownFields(fields, false));
    }
    if (value.is_null()) continue;
    Value v;
    const std::string name = "\"" + key + "\"";
    switch (field->kind) {
      case Kind::kTake:
        if (value.is_number_integer() && value.get<std::int64_t>() >= 0) {
          v.text = std::to_string(value.get<std::int64_t>());
        } else if (value.is_string()) {
          v.text = value.get<std::string>();
          if (v.text.empty())
            return InvalidArgument(name + " must not be empty");
        } else {
          return InvalidArgument(name +
                                 " must be a take id or \"session/name\"");
        }
        if (Status s = CheckText(key, v.text, limits); !s.ok()) return s;
        break;
      case Kind::kText:
        if (!value.is_string()) return InvalidArgument(name + " must be text");
        v.text = value.get<std::string>();
        if (key != "bvh" && key != "file_base64") {
          if (Status s = CheckText(key, v.text, limits); !s.ok()) return s;
        }
        break;
      case Kind::kNumber:
        if (!value.is_number())
          return InvalidArgument(name + " must be a number of seconds");
        v.number = value.get<double>();
        if (Status s = CheckNumber(field->name, v.number); !s.ok()) return s;
        break;
      case Kind::kInteger:
        if (!value.is_number_integer() && !value.is_number_unsigned()) {
          return InvalidArgument(name + " must be a whole number");
        }
        // Clamp before converting, so a huge value is reported, not wrapped.
        v.number = value.is_number_unsigned()
                       ? static_cast<double>(value.get<std::uint64_t>())
                       : static_cast<double>(value.get<std::int64_t>());
        break;
      case Kind::kFlag:
        if (!value.is_boolean())
          return InvalidArgument(name + " must be true or false");
        v.flag = value.get<bool>();
        break;
    }
    if (Status s = field->set(v, &out); !s.ok()) return s;
  }
  if (Status s = CheckBody(out, limits); !s.ok()) return s;
  return out;
}

Result<QueryBody> ParseQueryJsonText(std::string_view text,
                                     const QueryLimits& limits) {
  if (Status s =
          CheckJsonShape(text, limits.max_json_depth, limits.max_json_values);
      !s.ok()) {
    return s;
  }
  json j;
  try {
    j = json::parse(text.begin(), text.end());
  } catch (const json::exception& e) {
    // e.what() is "[json.exception.parse_error.101] parse error at ...":
    // the part after the bracket is what a person reads.
    std::string what = e.what();
    const std::size_t at = what.find("] ");
    if (at != std::string::npos) what = what.substr(at + 2);
    if (!IsValidUtf8(what)) what = "it is not valid UTF-8";
    return ParseError("the body is not valid JSON: " + what.substr(0, 300));
  }
  return ParseQueryJson(j, limits);
}

Result<QueryBody> ParseQueryParams(
    const std::multimap<std::string, std::string>& params, std::string bvh,
    const QueryLimits& limits) {
  const std::vector<Field> fields = Fields(limits);
  QueryBody out;
  out.bvh = std::move(bvh);
  for (const auto& [key, text] : params) {
    const Field* field = nullptr;
    for (const Field& f : fields) {
      if (key == f.name && f.in_params) field = &f;
    }
    if (field == nullptr) {
      return InvalidArgument("unknown parameter " + Quoted(key) +
                             " with a BVH body; the parameters are " +
                             KnownFields(fields, true));
    }
    if (params.count(key) > 1) {
      return InvalidArgument("parameter " + Quoted(key) + " is given twice");
    }
    if (!IsValidUtf8(text)) {
      return InvalidArgument("parameter " + Quoted(key) + " is not UTF-8");
    }
    Value v;
    const std::string name = "\"" + key + "\"";
    switch (field->kind) {
      case Kind::kText:
      case Kind::kTake:
        v.text = text;
        if (Status s = CheckText(key, v.text, limits); !s.ok()) return s;
        break;
      case Kind::kNumber: {
        Result<double> n = ParseNumber(text, name, 0, kMaxSeconds);
        if (!n.ok()) return n.status();
        v.number = *n;
        break;
      }
      case Kind::kInteger: {
        Result<std::int64_t> n = ParseInteger(text, name, 1, limits.max_k);
        if (!n.ok()) return n.status();
        v.number = static_cast<double>(*n);
        break;
      }
      case Kind::kFlag: {
        Result<bool> f = ParseFlag(text, name);
        if (!f.ok()) return f.status();
        v.flag = *f;
        break;
      }
    }
    if (Status s = field->set(v, &out); !s.ok()) return s;
  }
  if (Status s = CheckBody(out, limits); !s.ok()) return s;
  return out;
}

Result<json> UploadAsQueryJson(
    const std::multimap<std::string, std::string>& params,
    std::string_view bytes, bool bvh_text, const QueryLimits& limits) {
  // The same checks and messages as the upload itself gets.
  Result<QueryBody> body =
      ParseQueryParams(params, std::string(bytes.substr(0, 1)), limits);
  if (!body.ok()) return body.status();
  json out = json::object();
  for (const Field& f : Fields(limits)) {
    const auto it = params.find(f.name);
    if (it == params.end()) continue;
    const std::string& text = it->second;
    switch (f.kind) {
      case Kind::kNumber: {
        double v = 0;
        std::from_chars(text.data(), text.data() + text.size(), v);
        out[f.name] = v;
        break;
      }
      case Kind::kInteger: {
        std::int64_t v = 0;
        std::from_chars(text.data(), text.data() + text.size(), v);
        out[f.name] = v;
        break;
      }
      case Kind::kFlag:
        out[f.name] = *ParseFlag(text, f.name);
        break;
      case Kind::kText:
      case Kind::kTake:
        out[f.name] = text;
        break;
    }
  }
  if (bvh_text && IsValidUtf8(bytes)) {
    out["bvh"] = std::string(bytes);
  } else {
    out["file_base64"] = Base64Encode(bytes);
  }
  return out;
}

}  // namespace mocapdb::server
