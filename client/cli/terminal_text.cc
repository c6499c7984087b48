#include "client/cli/terminal_text.h"

#include <fmt/format.h>

namespace rgbd::cli {
namespace {

// The length (1-4) of the valid UTF-8 character at text[at] (RFC 3629) with its code point in
// *code_point, or 0 when the bytes there are not one: a stray continuation byte, a truncated
// sequence, an overlong form, a surrogate or a value past U+10FFFF.
size_t DecodeUtf8(std::string_view text, size_t at, char32_t* code_point) {
  const auto lead = static_cast<unsigned char>(text[at]);
  if (lead < 0x80) {
    *code_point = lead;
    return 1;
  }
  size_t length = 0;
  char32_t value = 0, smallest = 0;
  if ((lead & 0xE0) == 0xC0) {
    length = 2, value = lead & 0x1F, smallest = 0x80;
  } else if ((lead & 0xF0) == 0xE0) {
    length = 3, value = lead & 0x0F, smallest = 0x800;
  } else if ((lead & 0xF8) == 0xF0) {
    length = 4, value = lead & 0x07, smallest = 0x10000;
  } else {
    return 0;
  }
  if (at + length > text.size()) return 0;
  for (size_t i = 1; i < length; ++i) {
    const auto next = static_cast<unsigned char>(text[at + i]);
    if ((next & 0xC0) != 0x80) return 0;
    value = (value << 6) | (next & 0x3F);
  }
  if (value < smallest || value > 0x10FFFF || (value >= 0xD800 && value <= 0xDFFF)) return 0;
  *code_point = value;
  return length;
}

// Characters a terminal acts on or that reorder the rest of the line (terminal_text.h).
bool IsUnsafe(char32_t c) {
  return c < 0x20 || c == 0x7F || (c >= 0x80 && c <= 0x9F) || (c >= 0x2028 && c <= 0x202E) ||
         (c >= 0x2066 && c <= 0x2069);
}

}  // namespace

std::string TerminalSafe(std::string_view text) {
  std::string out;
  out.reserve(text.size());
  for (size_t at = 0; at < text.size();) {
    char32_t c = 0;
    const size_t length = DecodeUtf8(text, at, &c);
    if (length == 0) {
      out += fmt::format("\\x{:02x}", static_cast<unsigned char>(text[at]));
      ++at;
      continue;
    }
    if (!IsUnsafe(c)) {
      out.append(text.substr(at, length));
    } else if (c < 0x80) {
      out += fmt::format("\\x{:02x}", static_cast<unsigned>(c));
    } else {
      out += fmt::format("\\u{:04x}", static_cast<unsigned>(c));
    }
    at += length;
  }
  return out;
}

std::string OneLine(std::string_view text) {
  std::string line(text);
  for (char& c : line) {
    if (c == '\n' || c == '\r') c = ' ';
  }
  return TerminalSafe(line);
}

std::string JsonForTerminal(const nlohmann::json& json) {
  const std::string dumped = json.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  std::string out;
  out.reserve(dumped.size());
  for (size_t at = 0; at < dumped.size();) {
    char32_t c = 0;
    const size_t length = DecodeUtf8(dumped, at, &c);
    if (length == 0) {  // not after the replace handler; copied as it is
      out += dumped[at++];
      continue;
    }
    // C0 controls never come raw out of dump() (it writes \n, \u001b, ...).
    if (IsUnsafe(c)) {
      out += fmt::format("\\u{:04x}", static_cast<unsigned>(c));
    } else {
      out.append(dumped, at, length);
    }
    at += length;
  }
  return out;
}

}  // namespace rgbd::cli
