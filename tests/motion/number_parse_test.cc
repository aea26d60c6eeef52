#include "engine/motion/number_parse.h"

#include <gtest/gtest.h>

#include <charconv>
#include <cmath>
#include <cstring>
#include <random>
#include <string>

namespace mocapdb {
namespace {

double FromChars(const std::string& s) {
  double v = 0;
  const char* b = s.data();
  if (*b == '+') ++b;
  std::from_chars(b, s.data() + s.size(), v);
  return v;
}

TEST(NumberParseTest, MatchesFromCharsBitForBit) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> mag(-8, 8);
  std::uniform_int_distribution<int> prec(0, 17);
  char buf[64];
  for (int i = 0; i < 200000; ++i) {
    const double v = std::pow(10.0, mag(rng)) * (i % 2 ? -1 : 1);
    const int p = prec(rng);
    const char* fmt = (i % 3 == 0) ? "%.*e" : "%.*f";
    std::snprintf(buf, sizeof buf, fmt, p, v);
    const std::string s(buf);
    double got = 0;
    ASSERT_TRUE(ParseNumberToken(s, &got)) << s;
    const double want = FromChars(s);
    ASSERT_EQ(std::memcmp(&got, &want, sizeof got), 0)
        << s << " got " << got << " want " << want;
  }
}

TEST(NumberParseTest, AcceptsBvhStyleNumbers) {
  struct Case {
    const char* text;
    double value;
  } cases[] = {{".0083333", 0.0083333},
               {"1.87e-05", 1.87e-05},
               {"-0", -0.0},
               {"+2.5", 2.5},
               {"5.", 5.0},
               {"0.000000", 0.0},
               {"1E3", 1000.0},
               {"-4.5e+2", -450.0},
               {"00012", 12.0},
               {"123456789012345678901234", 1.2345678901234568e23},
               {"0.1234567890123456789", 0.1234567890123456789},
               {"1e-400", 0.0}};
  for (const Case& c : cases) {
    double v = 1;
    ASSERT_TRUE(ParseNumberToken(c.text, &v)) << c.text;
    EXPECT_EQ(v, c.value) << c.text;
  }
  double v = 0;
  ASSERT_TRUE(ParseNumberToken("-0", &v));
  EXPECT_TRUE(std::signbit(v));
}

TEST(NumberParseTest, RejectsMalformedTokens) {
  for (const char* s : {"", ".", "-", "+", "e5", "1e", "1e+", "1.2.3", "1,5",
                        "12abc", "--1", "0x10", "1e5.5"}) {
    double v;
    EXPECT_FALSE(ParseNumberToken(s, &v)) << "'" << s << "'";
  }
}

TEST(NumberParseTest, NonFiniteTokensParseAsNonFinite) {
  // The reader reports these as "non-finite"; the parser must not hide them.
  for (const char* s : {"nan", "inf", "-inf", "1e400", "-1e999"}) {
    double v = 0;
    ASSERT_TRUE(ParseNumberToken(s, &v)) << s;
    EXPECT_FALSE(std::isfinite(v)) << s;
  }
}

}  // namespace
}  // namespace mocapdb
