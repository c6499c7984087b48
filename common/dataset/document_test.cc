#include "common/dataset/document.h"

#include <gtest/gtest.h>

#include <string>

namespace rgbd {
namespace {

std::vector<double> Numbers(const DocumentNode& root, const char* key) {
  const DocumentNode* node = root.Find(key);
  EXPECT_NE(node, nullptr) << key;
  if (node == nullptr) return {};
  absl::StatusOr<std::vector<double>> values = DocumentNumbers(*node, key);
  EXPECT_TRUE(values.ok()) << values.status();
  return values.ok() ? *values : std::vector<double>{};
}

// What OpenCV's FileStorage writes: directive, document start, nested maps, reals like "5000.",
// flow sequences wrapped over several lines.
TEST(DocumentTest, ReadsWhatOpenCvWrites) {
  const char* text =
      "%YAML:1.0\n"
      "---\n"
      "color:\n"
      "   width: 640\n"
      "   fx: 5.3574662339851989e+02\n"
      "   dist: [ -2.6473215493635904e-01, -4.7950971569237374e-02,\n"
      "       1.7825688203855045e-03, -2.9041203231558801e-04,\n"
      "       2.4375327560001064e-01 ]\n"
      "depth_units_per_metre: 5000.\n"
      "board: [ 9., 6., 2.5000000000000001e-02 ]\n";
  absl::StatusOr<DocumentNode> root = ParseYamlDocument(text);
  ASSERT_TRUE(root.ok()) << root.status();
  ASSERT_TRUE(root->IsMap());
  ASSERT_EQ(root->entries.size(), 3u);
  const DocumentNode* color = root->Find("color");
  ASSERT_NE(color, nullptr);
  EXPECT_EQ(Numbers(*color, "width"), std::vector<double>{640});
  EXPECT_DOUBLE_EQ(Numbers(*color, "fx")[0], 535.74662339851989);
  ASSERT_EQ(Numbers(*color, "dist").size(), 5u);
  EXPECT_DOUBLE_EQ(Numbers(*color, "dist")[4], 0.24375327560001064);
  EXPECT_EQ(Numbers(*root, "depth_units_per_metre"), std::vector<double>{5000});
  EXPECT_EQ(Numbers(*root, "board"), (std::vector<double>{9, 6, 0.025}));
}

// What people write by hand: comments, block sequences, "- key: value" items, flow maps, quotes.
TEST(DocumentTest, ReadsHandWrittenYaml) {
  const char* text =
      "# a calibration\n"
      "color: {width: 640, height: 480, fx: 525, name: \"a # not a comment\"}  # trailing comment\n"
      "dist:\n"
      "- 0.1\n"
      "- -0.2\n"
      "views:\n"
      "  - id: 1\n"
      "    ok: true\n"
      "  - id: 2\n"
      "empty:\n"
      "quoted: 'it''s'\n"
      "plain: it's fine\n";
  absl::StatusOr<DocumentNode> root = ParseYamlDocument(text);
  ASSERT_TRUE(root.ok()) << root.status();
  const DocumentNode* color = root->Find("color");
  ASSERT_NE(color, nullptr);
  EXPECT_EQ(Numbers(*color, "height"), std::vector<double>{480});
  EXPECT_EQ(color->Find("name")->scalar, "a # not a comment");
  EXPECT_EQ(Numbers(*root, "dist"), (std::vector<double>{0.1, -0.2}));
  const DocumentNode* views = root->Find("views");
  ASSERT_NE(views, nullptr);
  ASSERT_EQ(views->items.size(), 2u);
  EXPECT_EQ(views->items[0].Find("ok")->scalar, "true");
  EXPECT_EQ(Numbers(views->items[1], "id"), std::vector<double>{2});
  EXPECT_EQ(root->Find("empty")->kind, DocumentNode::Kind::kNull);
  EXPECT_EQ(root->Find("quoted")->scalar, "it's");
  EXPECT_EQ(root->Find("plain")->scalar, "it's fine");
}

TEST(DocumentTest, ReadsJson) {
  absl::StatusOr<DocumentNode> root =
      ParseJsonDocument(R"({"color": {"width": 640, "fx": 517.3, "dist": [0.26, -0.95]}, "flag": true, "n": null})");
  ASSERT_TRUE(root.ok()) << root.status();
  const DocumentNode* color = root->Find("color");
  ASSERT_NE(color, nullptr);
  EXPECT_EQ(Numbers(*color, "fx"), std::vector<double>{517.3});
  EXPECT_EQ(Numbers(*color, "dist"), (std::vector<double>{0.26, -0.95}));
  EXPECT_EQ(root->Find("flag")->scalar, "true");
  EXPECT_EQ(root->Find("n")->kind, DocumentNode::Kind::kNull);
}

// Each malformed input is an InvalidArgument naming the line, never a hang or a crash.
TEST(DocumentTest, RefusesMalformedYamlWithTheLine) {
  const struct {
    const char* text;
    const char* message;
  } cases[] = {
      {"a: 1\n\tb: 2\n", "line 2"},                     // tab indentation
      {"a: [1, 2\nb: 3\n", "unterminated"},             // flow never closed
      {"a: 1]\n", "closing bracket"},                   // unbalanced
      {"a: 1\na: 2\n", "duplicate key 'a'"},            // duplicate
      {"a:\n    b: 1\n  c: 2\n", "line 3"},             // dedent to a level that does not exist
      {"a: 1\n  b: 2\n", "line 2"},                     // a scalar cannot have children
      {"a: &anchor 1\n", "not supported"},              // anchors
      {"a: |\n  text\n", "not supported"},              // block scalars
      {"a: \"open\n", "unterminated quoted"},           // multi-line quoted scalar
      {"a: 1\n---\nb: 2\n", "more than one document"},  // two documents
      {"a: 1\nno colon here\n", "line 2"},              // not a key
      {"a: [1 2] x\n", "line 1"},                       // text after a flow value
      {"a: {b 1}\nc\x01: 2\n", "control byte"},         // not text
  };
  for (const auto& c : cases) {
    absl::StatusOr<DocumentNode> root = ParseYamlDocument(c.text);
    ASSERT_FALSE(root.ok()) << c.text;
    EXPECT_EQ(root.status().code(), absl::StatusCode::kInvalidArgument) << c.text;
    EXPECT_NE(root.status().message().find(c.message), std::string::npos) << c.text << " -> " << root.status();
  }
}

TEST(DocumentTest, BoundsNestingAndSize) {
  const std::string deep_flow = "a: " + std::string(1000, '[') + std::string(1000, ']') + "\n";
  EXPECT_NE(ParseYamlDocument(deep_flow).status().message().find("nesting too deep"), std::string::npos);
  std::string deep_block;
  for (int i = 0; i < 100; ++i) deep_block += std::string(static_cast<size_t>(i), ' ') + "k:\n";
  EXPECT_NE(ParseYamlDocument(deep_block).status().message().find("nesting too deep"), std::string::npos);
  const std::string deep_json = std::string(100000, '[') + std::string(100000, ']');
  EXPECT_FALSE(ParseJsonDocument(deep_json).ok());
  EXPECT_FALSE(ParseYamlDocument(std::string(kMaxDocumentBytes + 1, ' ')).ok());
  EXPECT_FALSE(ParseJsonDocument("{\"a\": 1").ok());
}

TEST(DocumentTest, NumbersAreFiniteAndWhole) {
  DocumentNode node;
  node.kind = DocumentNode::Kind::kScalar;
  for (const char* good : {"5000.", "+1.5", "-2e-3", "7"}) {
    node.scalar = good;
    EXPECT_TRUE(DocumentNumber(node, "x").ok()) << good;
  }
  for (const char* bad : {"", "1.0.0", "inf", "nan", "1e999", "0x10", "12abc", " 1"}) {
    node.scalar = bad;
    EXPECT_FALSE(DocumentNumber(node, "x").ok()) << bad;
  }
}

}  // namespace
}  // namespace rgbd
