#include "client/cli/terminal_text.h"

#include <gtest/gtest.h>

namespace rgbd::cli {
namespace {

TEST(TerminalTextTest, KeepsPrintableAsciiAndValidUtf8) {
  EXPECT_EQ(TerminalSafe("fr1/rpy scan #2 (100%)"), "fr1/rpy scan #2 (100%)");
  EXPECT_EQ(TerminalSafe("K\u00fcche \u5ba2\u5385 \U0001f4f7"), "K\u00fcche \u5ba2\u5385 \U0001f4f7");
  EXPECT_EQ(TerminalSafe(""), "");
}

TEST(TerminalTextTest, EscapesC0DelAndC1Controls) {
  EXPECT_EQ(TerminalSafe("a\x1b[2Jb"), "a\\x1b[2Jb");                 // clear screen
  EXPECT_EQ(TerminalSafe("\x1b]0;owned\x07"), "\\x1b]0;owned\\x07");  // OSC: window title
  EXPECT_EQ(TerminalSafe("line\nnext\ttab\r"), "line\\x0anext\\x09tab\\x0d");
  EXPECT_EQ(TerminalSafe(std::string("nul\0end", 7)), "nul\\x00end");
  EXPECT_EQ(TerminalSafe("del\x7f"), "del\\x7f");
  EXPECT_EQ(TerminalSafe("csi\u009b2J"), "csi\\u009b2J");                         // U+009B, one-character CSI
  EXPECT_EQ(TerminalSafe("\xc2\x80\xc2\x9f\xc2\xa0"), "\\u0080\\u009f\xc2\xa0");  // C1 ends at U+009F
}

TEST(TerminalTextTest, EscapesBidiOverridesAndLineSeparators) {
  EXPECT_EQ(TerminalSafe("a\u202eb"), "a\\u202eb");  // right-to-left override
  EXPECT_EQ(TerminalSafe("\xe2\x81\xa6x\xe2\x81\xa9"), "\\u2066x\\u2069");
  EXPECT_EQ(TerminalSafe("\xe2\x80\xa8"), "\\u2028");
}

TEST(TerminalTextTest, EscapesEveryByteThatIsNotUtf8) {
  EXPECT_EQ(TerminalSafe("\xff\xfe"), "\\xff\\xfe");
  EXPECT_EQ(TerminalSafe(std::string("\x9b") + "2J"), "\\x9b2J");       // a raw C1 byte (8-bit CSI)
  EXPECT_EQ(TerminalSafe("\xc3"), "\\xc3");                             // truncated
  EXPECT_EQ(TerminalSafe("\xc0\xaf"), "\\xc0\\xaf");                    // overlong '/'
  EXPECT_EQ(TerminalSafe("\xe0\x80\x9b"), "\\xe0\\x80\\x9b");           // overlong U+001B... shaped
  EXPECT_EQ(TerminalSafe("\xed\xa0\x80"), "\\xed\\xa0\\x80");           // a surrogate
  EXPECT_EQ(TerminalSafe("\xf4\x90\x80\x80"), "\\xf4\\x90\\x80\\x80");  // past U+10FFFF
}

TEST(TerminalTextTest, OneLineTurnsLineBreaksIntoSpaces) {
  EXPECT_EQ(OneLine("first\nsecond\r\nthird\x1b[2J"), "first second  third\\x1b[2J");
}

TEST(TerminalTextTest, JsonStaysValidAndCarriesTheSameStrings) {
  const nlohmann::json job = {{"name", "evil\x1b[2J\x7f\xc2\x9b\xe2\x80\xae"}, {"frames", 3}};
  const std::string out = JsonForTerminal(job);
  for (char c : out) {
    const auto byte = static_cast<unsigned char>(c);
    EXPECT_TRUE(byte >= 0x20 && byte != 0x7f) << "raw control byte " << int(byte) << " in " << out;
  }
  EXPECT_EQ(out.find("\xc2\x9b"), std::string::npos) << out;
  EXPECT_EQ(out.find("\xe2\x80\xae"), std::string::npos) << out;
  const nlohmann::json back = nlohmann::json::parse(out);
  EXPECT_EQ(back, job);
  // Invalid UTF-8 does not throw (nlohmann's dump() would): replaced by U+FFFD.
  const nlohmann::json bad = {{"name", std::string("a\xff") + "b"}};
  EXPECT_EQ(nlohmann::json::parse(JsonForTerminal(bad)).at("name"), "a\ufffdb");
}

}  // namespace
}  // namespace rgbd::cli
