// A small, bounded reader for the configuration documents the project accepts from users
// (calibration files, docs/calibration.md): the YAML subset OpenCV's FileStorage writes and people
// write by hand (block maps by indentation, block and flow sequences, flow maps, plain and quoted
// scalars, comments, a `%YAML` directive and `---`), and JSON.
//
// Why not cv::FileStorage: its YAML parser never returns on some malformed inputs (the calibration
// fuzzer found two, server/fuzz/findings/calibration), and a server that parses uploaded files
// cannot hang on one. This reader is linear in the input, refuses inputs over `kMaxDocumentBytes`
// and nesting deeper than `kMaxDocumentDepth`, and reports errors with a line number. It does not
// implement anchors, aliases, tags, multi-line or folded scalars, or multiple documents: those are
// refused with an error rather than misread.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"

namespace rgbd {

inline constexpr size_t kMaxDocumentBytes = 1 << 20;
inline constexpr int kMaxDocumentDepth = 32;

// One node of a parsed document. Scalars keep their text; numbers are read on demand.
struct DocumentNode {
  enum class Kind { kNull, kScalar, kSequence, kMap };
  Kind kind = Kind::kNull;
  std::string scalar;                                         // kScalar
  std::vector<DocumentNode> items;                            // kSequence
  std::vector<std::pair<std::string, DocumentNode>> entries;  // kMap, in file order

  // Declared here and defaulted below the struct: `entries` holds pairs of this (still incomplete)
  // type, and clang instantiates their destructor where the implicit one would be defined.
  DocumentNode();
  DocumentNode(const DocumentNode&);
  DocumentNode(DocumentNode&&) noexcept;
  DocumentNode& operator=(const DocumentNode&);
  DocumentNode& operator=(DocumentNode&&) noexcept;
  ~DocumentNode();

  bool IsMap() const { return kind == Kind::kMap; }
  // The value of `key` in a map; nullptr when absent or when this node is not a map.
  const DocumentNode* Find(std::string_view key) const;
};

inline DocumentNode::DocumentNode() = default;
inline DocumentNode::DocumentNode(const DocumentNode&) = default;
inline DocumentNode::DocumentNode(DocumentNode&&) noexcept = default;
inline DocumentNode& DocumentNode::operator=(const DocumentNode&) = default;
inline DocumentNode& DocumentNode::operator=(DocumentNode&&) noexcept = default;
inline DocumentNode::~DocumentNode() = default;

// YAML (the subset above). InvalidArgument with "line N: ..." on anything else.
absl::StatusOr<DocumentNode> ParseYamlDocument(std::string_view text);
// JSON (RFC 8259, through nlohmann::json). InvalidArgument on a syntax error or excessive nesting.
absl::StatusOr<DocumentNode> ParseJsonDocument(std::string_view text);

// A scalar as a finite number (OpenCV writes reals as `5000.` or `5.25e+02`); InvalidArgument
// naming `what` otherwise.
absl::StatusOr<double> DocumentNumber(const DocumentNode& node, const std::string& what);
// A sequence of finite numbers (a scalar counts as a sequence of one).
absl::StatusOr<std::vector<double>> DocumentNumbers(const DocumentNode& node, const std::string& what);

}  // namespace rgbd
