// Text from the server (session and job names, stage names, errors) made safe to print on a
// terminal. A client chooses its session's name, and an admin's `rgbd list` prints everyone's:
// a name holding "\x1b[2J" or an OSC sequence would clear, retitle or rewrite the admin's
// terminal. So every string the CLI prints from the server goes through TerminalSafe, and the
// --json output through JsonForTerminal.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

namespace rgbd::cli {

// `text` with every character a terminal could act on written as an escape, the rest (printable
// ASCII and valid UTF-8, e.g. "Küche") unchanged:
//   C0 controls (0x00-0x1f, newline and tab too) and DEL (0x7f)   \xNN, e.g. "\x1b"
//   C1 controls (U+0080-U+009F; U+009B is a one-character CSI)     \uNNNN, e.g. "\u009b"
//   bidirectional overrides and isolates (U+202A-U+202E,
//   U+2066-U+2069) and the line/paragraph separators U+2028-9     \uNNNN (they reorder or break
//                                                                  what follows them on the line)
//   bytes that are not valid UTF-8 (overlong forms, surrogates,
//   truncated sequences, past U+10FFFF)                            \xNN per byte
std::string TerminalSafe(std::string_view text);

// A message as one line for stderr: newlines and carriage returns become spaces, then
// TerminalSafe.
std::string OneLine(std::string_view text);

// `json.dump()` for stdout that is still valid JSON and safe on a terminal: nlohmann writes C0
// controls as \u00NN already; DEL, C1 controls and the characters above become \u escapes too
// (they can only occur inside strings, so the document means the same), and invalid UTF-8 is
// replaced by U+FFFD instead of throwing.
std::string JsonForTerminal(const nlohmann::json& json);

}  // namespace rgbd::cli
