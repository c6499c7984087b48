#include "common/dataset/document.h"

#include <charconv>
#include <cmath>
#include <nlohmann/json.hpp>
#include <unordered_set>

#include "absl/strings/str_cat.h"

namespace rgbd {

const DocumentNode* DocumentNode::Find(std::string_view key) const {
  if (kind != Kind::kMap) return nullptr;
  for (const auto& [name, value] : entries) {
    if (name == key) return &value;
  }
  return nullptr;
}

namespace {

absl::Status LineError(int line, const std::string& message) {
  return absl::InvalidArgumentError(absl::StrCat("line ", line, ": ", message));
}

bool IsSpace(char c) { return c == ' ' || c == '\t'; }

std::string_view TrimRight(std::string_view s) {
  while (!s.empty() && IsSpace(s.back())) s.remove_suffix(1);
  return s;
}

std::string_view Trim(std::string_view s) {
  while (!s.empty() && IsSpace(s.front())) s.remove_prefix(1);
  return TrimRight(s);
}

// A quote opens a quoted scalar only where a scalar can start (so "it's" stays plain text), and
// '#' opens a comment only at the start or after white space (YAML 1.2 §6.6).
bool CanStartToken(std::string_view s, size_t i) {
  return i == 0 || IsSpace(s[i - 1]) || s[i - 1] == '[' || s[i - 1] == '{' || s[i - 1] == ',' || s[i - 1] == ':';
}

// One physical line of YAML: its length without the comment, and the change of flow-bracket
// depth over it. Quoted scalars must end on their line (multi-line ones are refused).
struct LineScan {
  size_t length = 0;
  int depth_change = 0;
  bool negative = false;  // a closing bracket without its opening one
  bool open_quote = false;
};

LineScan ScanLine(std::string_view s, int depth_before) {
  LineScan scan;
  scan.length = s.size();
  char quote = 0;
  int depth = depth_before;
  for (size_t i = 0; i < s.size(); ++i) {
    const char c = s[i];
    if (quote == '"') {
      if (c == '\\') {
        ++i;
      } else if (c == '"') {
        quote = 0;
      }
      continue;
    }
    if (quote == '\'') {
      if (c == '\'') {
        if (i + 1 < s.size() && s[i + 1] == '\'') {
          ++i;  // '' is an escaped quote inside a single-quoted scalar
        } else {
          quote = 0;
        }
      }
      continue;
    }
    if ((c == '"' || c == '\'') && CanStartToken(s, i)) {
      quote = c;
    } else if (c == '#' && (i == 0 || IsSpace(s[i - 1]))) {
      scan.length = i;
      break;
    } else if (c == '[' || c == '{') {
      ++depth;
    } else if (c == ']' || c == '}') {
      if (--depth < 0) scan.negative = true;
    }
  }
  scan.open_quote = quote != 0;
  scan.depth_change = depth - depth_before;
  return scan;
}

// A logical line: a physical one, or several joined while a flow collection stays open.
struct Line {
  int number = 0;
  int indent = 0;
  std::string text;
};

absl::StatusOr<std::vector<Line>> SplitLines(std::string_view text) {
  std::vector<Line> lines;
  bool document_started = false;
  bool content = false;
  int flow_depth = 0;
  int number = 0;
  for (size_t start = 0; start < text.size();) {
    size_t end = text.find('\n', start);
    if (end == std::string_view::npos) end = text.size();
    std::string_view raw = text.substr(start, end - start);
    start = end + 1;
    ++number;
    if (!raw.empty() && raw.back() == '\r') raw.remove_suffix(1);
    for (const char c : raw) {
      const auto byte = static_cast<unsigned char>(c);
      if ((byte < 0x20 && c != '\t') || byte == 0x7f) {
        return LineError(number, absl::StrCat("not text (control byte ", static_cast<int>(byte), ")"));
      }
    }
    const LineScan scan = ScanLine(raw, flow_depth);
    if (scan.open_quote) return LineError(number, "unterminated quoted scalar (multi-line scalars are not supported)");
    if (scan.negative) return LineError(number, "closing bracket without an opening one");
    const std::string_view body = TrimRight(raw.substr(0, scan.length));
    if (flow_depth > 0) {  // the continuation of an open flow collection: indentation does not matter
      lines.back().text.append(" ").append(Trim(body));
      flow_depth += scan.depth_change;
      continue;
    }
    if (body.empty()) continue;
    size_t indent = 0;
    while (indent < body.size() && body[indent] == ' ') ++indent;
    if (body[indent] == '\t') return LineError(number, "tab in indentation");
    const std::string_view rest = body.substr(indent);
    if (indent == 0 && rest.front() == '%') {
      if (content || document_started) return LineError(number, "directive after the document start");
      continue;
    }
    if (indent == 0 && rest.substr(0, 3) == "---" && (rest.size() == 3 || IsSpace(rest[3]))) {
      if (content || document_started) return LineError(number, "more than one document");
      if (!Trim(rest.substr(3)).empty()) return LineError(number, "content on the '---' line is not supported");
      document_started = true;
      continue;
    }
    if (indent == 0 && rest == "...") break;
    content = true;
    lines.push_back({number, static_cast<int>(indent), std::string(rest)});
    flow_depth += scan.depth_change;  // only content lines open flow collections
  }
  if (flow_depth > 0) return LineError(number, "unterminated flow collection ('[' or '{' without its end)");
  return lines;
}

bool IsSequenceItem(std::string_view text) {
  return text == "-" || (text.size() > 1 && text[0] == '-' && IsSpace(text[1]));
}

// The ':' that makes a block line `key: value`: outside quotes and brackets, followed by white
// space or the end of the line. npos when the line is not a mapping entry.
size_t FindMappingColon(std::string_view s) {
  if (!s.empty() && (s[0] == '[' || s[0] == '{')) return std::string_view::npos;
  char quote = 0;
  int depth = 0;
  for (size_t i = 0; i < s.size(); ++i) {
    const char c = s[i];
    if (quote != 0) {
      if (quote == '"' && c == '\\') {
        ++i;
      } else if (c == quote) {
        quote = 0;
      }
      continue;
    }
    if ((c == '"' || c == '\'') && CanStartToken(s, i)) {
      quote = c;
    } else if (c == '[' || c == '{') {
      ++depth;
    } else if (c == ']' || c == '}') {
      --depth;
    } else if (c == ':' && depth == 0 && (i + 1 == s.size() || IsSpace(s[i + 1]))) {
      return i;
    }
  }
  return std::string_view::npos;
}

// A flow value (scalar, [sequence], {map}) on one logical line.
class FlowParser {
 public:
  FlowParser(std::string_view text, int line) : s_(text), line_(line) {}

  absl::StatusOr<DocumentNode> ParseAll(int depth) {
    absl::StatusOr<DocumentNode> node = Value(depth, /*in_flow=*/false);
    if (!node.ok()) return node;
    SkipSpace();
    if (i_ != s_.size())
      return Error(absl::StrCat("unexpected text after the value: '", std::string(s_.substr(i_, 20)), "'"));
    return node;
  }

  // A map key, quoted or plain (already cut at its ':').
  absl::StatusOr<std::string> Key() {
    SkipSpace();
    if (i_ < s_.size() && (s_[i_] == '"' || s_[i_] == '\'')) {
      absl::StatusOr<std::string> key = Quoted();
      if (!key.ok()) return key;
      SkipSpace();
      if (i_ != s_.size()) return Error("unexpected text after a quoted key");
      return key;
    }
    const std::string_view key = Trim(s_.substr(i_));
    if (key.empty()) return Error("empty key");
    if (key.front() == '[' || key.front() == '{' || key.front() == '?' || key.front() == '&' || key.front() == '*' ||
        key.front() == '!') {
      return Error(absl::StrCat("unsupported key '", std::string(key.substr(0, 20)), "'"));
    }
    return std::string(key);
  }

 private:
  absl::Status Error(const std::string& message) const { return LineError(line_, message); }

  void SkipSpace() {
    while (i_ < s_.size() && IsSpace(s_[i_])) ++i_;
  }

  absl::StatusOr<DocumentNode> Value(int depth, bool in_flow) {
    if (depth > kMaxDocumentDepth) return Error("nesting too deep");
    SkipSpace();
    DocumentNode node;
    if (i_ >= s_.size()) return node;
    const char c = s_[i_];
    if (c == '[') return Sequence(depth);
    if (c == '{') return Map(depth);
    if (c == '"' || c == '\'') {
      absl::StatusOr<std::string> text = Quoted();
      if (!text.ok()) return text.status();
      node.kind = DocumentNode::Kind::kScalar;
      node.scalar = *std::move(text);
      return node;
    }
    if (c == '&' || c == '*' || c == '!' || c == '|' || c == '>' || c == '@' || c == '`' || c == '?') {
      return Error(absl::StrCat("'", std::string(1, c), "' (anchors, aliases, tags, block scalars) is not supported"));
    }
    if (in_flow && (c == ',' || c == ']' || c == '}')) return node;  // an empty entry: null
    const size_t begin = i_;
    if (in_flow) {
      while (i_ < s_.size() && s_[i_] != ',' && s_[i_] != ']' && s_[i_] != '}' &&
             !(s_[i_] == ':' && (i_ + 1 == s_.size() || IsSpace(s_[i_ + 1]) || s_[i_ + 1] == ','))) {
        ++i_;
      }
    } else {
      i_ = s_.size();
    }
    const std::string_view text = TrimRight(s_.substr(begin, i_ - begin));
    if (text == "~" || text == "null" || text == "Null" || text == "NULL") return node;
    node.kind = DocumentNode::Kind::kScalar;
    node.scalar = std::string(text);
    return node;
  }

  absl::StatusOr<DocumentNode> Sequence(int depth) {
    ++i_;  // '['
    DocumentNode node;
    node.kind = DocumentNode::Kind::kSequence;
    while (true) {
      SkipSpace();
      if (i_ >= s_.size()) return Error("unterminated '['");
      if (s_[i_] == ']') {
        ++i_;
        return node;
      }
      absl::StatusOr<DocumentNode> item = Value(depth + 1, /*in_flow=*/true);
      if (!item.ok()) return item;
      node.items.push_back(*std::move(item));
      SkipSpace();
      if (i_ < s_.size() && s_[i_] == ',') {
        ++i_;
      } else if (i_ < s_.size() && s_[i_] == ']') {
        ++i_;
        return node;
      } else {
        return Error("expected ',' or ']' in a flow sequence");
      }
    }
  }

  absl::StatusOr<DocumentNode> Map(int depth) {
    ++i_;  // '{'
    DocumentNode node;
    node.kind = DocumentNode::Kind::kMap;
    std::unordered_set<std::string> keys;
    while (true) {
      SkipSpace();
      if (i_ >= s_.size()) return Error("unterminated '{'");
      if (s_[i_] == '}') {
        ++i_;
        return node;
      }
      std::string key;
      if (s_[i_] == '"' || s_[i_] == '\'') {
        absl::StatusOr<std::string> quoted = Quoted();
        if (!quoted.ok()) return quoted.status();
        key = *std::move(quoted);
      } else {
        const size_t begin = i_;
        while (i_ < s_.size() && s_[i_] != ':' && s_[i_] != ',' && s_[i_] != '}' && s_[i_] != '[' && s_[i_] != '{')
          ++i_;
        key = std::string(TrimRight(s_.substr(begin, i_ - begin)));
      }
      if (key.empty()) return Error("empty key in a flow map");
      SkipSpace();
      DocumentNode value;
      if (i_ < s_.size() && s_[i_] == ':') {
        ++i_;
        absl::StatusOr<DocumentNode> parsed = Value(depth + 1, /*in_flow=*/true);
        if (!parsed.ok()) return parsed;
        value = *std::move(parsed);
      }
      if (!keys.insert(key).second) return Error(absl::StrCat("duplicate key '", key, "'"));
      node.entries.emplace_back(std::move(key), std::move(value));
      SkipSpace();
      if (i_ < s_.size() && s_[i_] == ',') {
        ++i_;
      } else if (i_ < s_.size() && s_[i_] == '}') {
        ++i_;
        return node;
      } else {
        return Error("expected ',' or '}' in a flow map");
      }
    }
  }

  absl::StatusOr<std::string> Quoted() {
    const char quote = s_[i_++];
    std::string out;
    while (i_ < s_.size()) {
      const char c = s_[i_++];
      if (quote == '"' && c == '\\') {
        if (i_ >= s_.size()) break;
        const char e = s_[i_++];
        out.push_back(e == 'n' ? '\n' : e == 't' ? '\t' : e);
      } else if (c == quote) {
        if (quote == '\'' && i_ < s_.size() && s_[i_] == '\'') {
          out.push_back('\'');
          ++i_;
        } else {
          return out;
        }
      } else {
        out.push_back(c);
      }
    }
    return Error("unterminated quoted scalar");
  }

  std::string_view s_;
  int line_;
  size_t i_ = 0;
};

// Block structure by indentation. Lines are rewritten in place for "- key: value" items, whose
// content is a block at the column after the dash.
class BlockParser {
 public:
  explicit BlockParser(std::vector<Line> lines) : lines_(std::move(lines)) {}

  absl::StatusOr<DocumentNode> ParseDocument() {
    if (lines_.empty()) return DocumentNode{};
    absl::StatusOr<DocumentNode> root = Node(lines_[0].indent, 0);
    if (!root.ok()) return root;
    if (pos_ < lines_.size()) return LineError(lines_[pos_].number, "unexpected indentation");
    return root;
  }

 private:
  absl::StatusOr<DocumentNode> Node(int indent, int depth) {
    if (depth > kMaxDocumentDepth) return LineError(lines_[pos_].number, "nesting too deep");
    const Line& line = lines_[pos_];
    if (IsSequenceItem(line.text)) return Sequence(indent, depth);
    if (FindMappingColon(line.text) != std::string_view::npos) return Map(indent, depth);
    absl::StatusOr<DocumentNode> value = FlowParser(line.text, line.number).ParseAll(depth);
    ++pos_;
    return value;
  }

  absl::StatusOr<DocumentNode> Sequence(int indent, int depth) {
    DocumentNode node;
    node.kind = DocumentNode::Kind::kSequence;
    while (pos_ < lines_.size() && lines_[pos_].indent == indent && IsSequenceItem(lines_[pos_].text)) {
      Line& line = lines_[pos_];
      size_t skip = 1;
      while (skip < line.text.size() && IsSpace(line.text[skip])) ++skip;
      absl::StatusOr<DocumentNode> item;
      if (skip == line.text.size()) {  // "-" alone: the item is the block below, or null
        ++pos_;
        if (pos_ < lines_.size() && lines_[pos_].indent > indent) {
          item = Node(lines_[pos_].indent, depth + 1);
        } else {
          item = DocumentNode{};
        }
      } else {
        line.indent += static_cast<int>(skip);
        line.text.erase(0, skip);
        item = Node(line.indent, depth + 1);
      }
      if (!item.ok()) return item;
      node.items.push_back(*std::move(item));
    }
    return node;
  }

  absl::StatusOr<DocumentNode> Map(int indent, int depth) {
    DocumentNode node;
    node.kind = DocumentNode::Kind::kMap;
    std::unordered_set<std::string> keys;
    while (pos_ < lines_.size() && lines_[pos_].indent == indent) {
      const Line& line = lines_[pos_];
      const int number = line.number;
      if (IsSequenceItem(line.text)) return LineError(number, "a sequence item where a key was expected");
      const size_t colon = FindMappingColon(line.text);
      if (colon == std::string_view::npos) return LineError(number, "expected 'key: value'");
      absl::StatusOr<std::string> key = FlowParser(std::string_view(line.text).substr(0, colon), number).Key();
      if (!key.ok()) return key.status();
      if (!keys.insert(*key).second) return LineError(number, absl::StrCat("duplicate key '", *key, "'"));
      const std::string rest(Trim(std::string_view(line.text).substr(colon + 1)));
      ++pos_;
      absl::StatusOr<DocumentNode> value;
      if (rest.empty()) {
        if (pos_ < lines_.size() && lines_[pos_].indent > indent) {
          value = Node(lines_[pos_].indent, depth + 1);
        } else if (pos_ < lines_.size() && lines_[pos_].indent == indent && IsSequenceItem(lines_[pos_].text)) {
          value = Sequence(indent, depth + 1);  // "key:\n- a\n- b": a sequence needs no extra indentation
        } else {
          value = DocumentNode{};
        }
      } else {
        value = FlowParser(rest, number).ParseAll(depth + 1);
        if (value.ok() && pos_ < lines_.size() && lines_[pos_].indent > indent) {
          return LineError(lines_[pos_].number, "unexpected indentation (multi-line scalars are not supported)");
        }
      }
      if (!value.ok()) return value;
      node.entries.emplace_back(*std::move(key), *std::move(value));
    }
    return node;
  }

  std::vector<Line> lines_;
  size_t pos_ = 0;
};

absl::StatusOr<DocumentNode> FromJson(const nlohmann::json& json, int depth) {
  if (depth > kMaxDocumentDepth) return absl::InvalidArgumentError("JSON nesting too deep");
  DocumentNode node;
  if (json.is_object()) {
    node.kind = DocumentNode::Kind::kMap;
    for (const auto& [key, value] : json.items()) {
      absl::StatusOr<DocumentNode> child = FromJson(value, depth + 1);
      if (!child.ok()) return child;
      node.entries.emplace_back(key, *std::move(child));
    }
  } else if (json.is_array()) {
    node.kind = DocumentNode::Kind::kSequence;
    for (const auto& value : json) {
      absl::StatusOr<DocumentNode> child = FromJson(value, depth + 1);
      if (!child.ok()) return child;
      node.items.push_back(*std::move(child));
    }
  } else if (json.is_string()) {
    node.kind = DocumentNode::Kind::kScalar;
    node.scalar = json.get<std::string>();
  } else if (!json.is_null()) {  // numbers and booleans keep their JSON spelling
    node.kind = DocumentNode::Kind::kScalar;
    node.scalar = json.dump();
  }
  return node;
}

}  // namespace

absl::StatusOr<DocumentNode> ParseYamlDocument(std::string_view text) {
  if (text.size() > kMaxDocumentBytes) {
    return absl::InvalidArgumentError(absl::StrCat("document larger than ", kMaxDocumentBytes, " bytes"));
  }
  absl::StatusOr<std::vector<Line>> lines = SplitLines(text);
  if (!lines.ok()) return lines.status();
  return BlockParser(*std::move(lines)).ParseDocument();
}

absl::StatusOr<DocumentNode> ParseJsonDocument(std::string_view text) {
  if (text.size() > kMaxDocumentBytes) {
    return absl::InvalidArgumentError(absl::StrCat("document larger than ", kMaxDocumentBytes, " bytes"));
  }
  // nlohmann's parser keeps its own stack (no recursion), so deep nesting is parsed in linear time
  // and then refused by FromJson's depth bound.
  nlohmann::json json = nlohmann::json::parse(text.begin(), text.end(), nullptr, /*allow_exceptions=*/false);
  if (json.is_discarded()) return absl::InvalidArgumentError("not valid JSON");
  return FromJson(json, 0);
}

absl::StatusOr<double> DocumentNumber(const DocumentNode& node, const std::string& what) {
  if (node.kind != DocumentNode::Kind::kScalar) return absl::InvalidArgumentError(absl::StrCat(what, ": not a number"));
  std::string_view text = node.scalar;
  if (!text.empty() && text.front() == '+') text.remove_prefix(1);
  double value = 0;
  const auto [end, error] = std::from_chars(text.data(), text.data() + text.size(), value);
  if (text.empty() || error != std::errc() || end != text.data() + text.size() || !std::isfinite(value)) {
    return absl::InvalidArgumentError(absl::StrCat(what, ": '", node.scalar.substr(0, 40), "' is not a finite number"));
  }
  return value;
}

absl::StatusOr<std::vector<double>> DocumentNumbers(const DocumentNode& node, const std::string& what) {
  std::vector<double> values;
  if (node.kind == DocumentNode::Kind::kScalar) {
    absl::StatusOr<double> value = DocumentNumber(node, what);
    if (!value.ok()) return value.status();
    values.push_back(*value);
    return values;
  }
  if (node.kind != DocumentNode::Kind::kSequence) {
    return absl::InvalidArgumentError(absl::StrCat(what, ": not a list of numbers"));
  }
  for (const DocumentNode& item : node.items) {
    absl::StatusOr<double> value = DocumentNumber(item, what);
    if (!value.ok()) return value.status();
    values.push_back(*value);
  }
  return values;
}

}  // namespace rgbd
