// Small text helpers shared across modules. Header-only, no locale.
#pragma once

#include <string>
#include <string_view>

namespace mocapdb {

// ASCII lower case (bytes >= 0x80 kept as they are).
inline std::string AsciiLower(std::string_view s) {
  std::string out(s);
  for (char& c : out) {
    if (c >= 'A' && c <= 'Z') c = static_cast<char>(c - 'A' + 'a');
  }
  return out;
}

}  // namespace mocapdb
