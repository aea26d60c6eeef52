// Fast decimal parsing for BVH values. Ordinary decimals (digits forming an
// integer <= 2^53, |exponent| <= 22) take an exact fast path: one
// multiplication or division by an exactly representable power of ten rounds
// correctly (Clinger). Everything else
// falls back to std::from_chars, so results always equal from_chars.
#pragma once

#include <charconv>
#include <cmath>
#include <cstdint>
#include <string_view>

namespace mocapdb {

// Parses one number at [p, end). Accepts an optional sign (including '+'),
// digits with an optional '.', and an optional exponent; ".5", "5.", "-0",
// "1.87e-05" are valid. Also "inf"/"nan" (via from_chars), so callers must
// check finiteness. Returns the position after the number, or nullptr.
// Does not check what follows the number.
#if defined(__GNUC__)
#define MOCAPDB_ALWAYS_INLINE inline __attribute__((always_inline))
#else
#define MOCAPDB_ALWAYS_INLINE inline
#endif

MOCAPDB_ALWAYS_INLINE const char* ParseNumber(const char* p, const char* end,
                                              double* out) {
  static constexpr double kPow10[] = {
      1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,  1e8,  1e9,  1e10, 1e11,
      1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};
  bool negative = false;
  if (p < end && (*p == '-' || *p == '+')) {
    negative = *p == '-';
    ++p;
  }
  const char* const digits_start = p;
  // Every digit goes into the mantissa (leading zeros too); more than 19
  // digits may wrap, and such numbers take the from_chars path.
  std::uint64_t mantissa = 0;
  while (p < end && static_cast<unsigned>(*p - '0') < 10u) {
    mantissa = mantissa * 10 + static_cast<unsigned>(*p - '0');
    ++p;
  }
  int num_digits = static_cast<int>(p - digits_start);
  int exp10 = 0;
  if (p < end && *p == '.') {
    ++p;
    const char* const fraction_start = p;
    while (p < end && static_cast<unsigned>(*p - '0') < 10u) {
      mantissa = mantissa * 10 + static_cast<unsigned>(*p - '0');
      ++p;
    }
    exp10 = -static_cast<int>(p - fraction_start);
    num_digits -= exp10;
  }
  if (num_digits == 0) {
    // Not a decimal; let from_chars recognise inf/nan (and nothing else).
    if (p != digits_start || p >= end ||
        (*p != 'i' && *p != 'I' && *p != 'n' && *p != 'N')) {
      return nullptr;
    }
    auto r = std::from_chars(p, end, *out);
    if (r.ec != std::errc() || r.ptr == p) return nullptr;
    if (negative) *out = -*out;
    return r.ptr;
  }
  if (p < end && (*p == 'e' || *p == 'E')) {
    const char* e = p + 1;
    bool exp_negative = false;
    if (e < end && (*e == '-' || *e == '+')) {
      exp_negative = *e == '-';
      ++e;
    }
    if (e >= end || static_cast<unsigned>(*e - '0') >= 10u) return nullptr;
    int exponent = 0;
    while (e < end && static_cast<unsigned>(*e - '0') < 10u) {
      if (exponent < 100000) exponent = exponent * 10 + (*e - '0');
      ++e;
    }
    exp10 += exp_negative ? -exponent : exponent;
    p = e;
  }
  if (num_digits <= 19 && mantissa <= (std::uint64_t{1} << 53) &&
      exp10 >= -22 && exp10 <= 22) {
    double v = static_cast<double>(mantissa);
    v = exp10 < 0 ? v / kPow10[-exp10] : v * kPow10[exp10];
    *out = negative ? -v : v;
    return p;
  }
  const auto r = std::from_chars(digits_start, p, *out);
  if (r.ptr != p) return nullptr;
  if (r.ec == std::errc::result_out_of_range) {
    // Overflow to infinity / underflow to zero, as strtod would.
    *out = (exp10 > 0) ? HUGE_VAL : 0.0;
  } else if (r.ec != std::errc()) {
    return nullptr;
  }
  if (negative) *out = -*out;
  return p;
}

// Parses a whole token as one number; false if anything is left over.
inline bool ParseNumberToken(std::string_view token, double* out) {
  if (token.empty()) return false;
  const char* end = token.data() + token.size();
  return ParseNumber(token.data(), end, out) == end;
}

}  // namespace mocapdb
