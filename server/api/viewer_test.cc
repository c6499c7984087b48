// Tests of viewer.h over real HTTP on loopback: the page, the embedded assets
// with their content types, every module the page and the three.js add-ons
// import being served, the redirect, and nothing outside the embedded table
// being reachable.
#include "server/api/viewer.h"

#include <gtest/gtest.h>
#include <httplib.h>

#include <regex>
#include <set>
#include <thread>

#include "server/api/viewer_assets.h"
#include "server/http/http_server.h"

namespace rgbd::server {
namespace {

class ViewerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    RegisterViewerRoutes(router_);
    server_ = std::make_unique<http::HttpServer>(&router_, http::HttpLimits{});
    auto port = server_->Start("127.0.0.1", 0);
    ASSERT_TRUE(port.ok()) << port.status();
    port_ = *port;
    client_ = std::make_unique<httplib::Client>("127.0.0.1", port_);
  }
  void TearDown() override { server_->Stop(); }
  http::HttpRouter router_;
  std::unique_ptr<http::HttpServer> server_;
  int port_ = 0;
  std::unique_ptr<httplib::Client> client_;
};

// Module specifiers imported by a script: `import ... from '...'` and
// `import('...')`.
std::set<std::string> Imports(const std::string& script) {
  std::set<std::string> out;
  const std::regex from(R"((?:from|import)\s*\(?\s*'(three|three/addons/[^']+|\.\.?/[^']+)')");
  for (auto it = std::sregex_iterator(script.begin(), script.end(), from); it != std::sregex_iterator(); ++it) {
    out.insert((*it)[1]);
  }
  return out;
}

// Resolves a specifier the way the page's import map does ("three" and
// "three/addons/..."), relative ones against the importing asset's folder.
// Returns the asset path.
std::string Resolve(const std::string& specifier, const std::string& from_asset) {
  if (specifier == "three") return "build/three.module.min.js";
  if (specifier.rfind("three/addons/", 0) == 0) return specifier.substr(13);
  std::string dir = from_asset.substr(0, from_asset.rfind('/') + 1);
  std::string rest = specifier;
  while (rest.rfind("../", 0) == 0) {
    rest = rest.substr(3);
    dir = dir.substr(0, dir.rfind('/', dir.size() - 2) + 1);
  }
  if (rest.rfind("./", 0) == 0) rest = rest.substr(2);
  return dir + rest;
}

TEST_F(ViewerTest, ServesThePageAndEveryModuleItImports) {
  auto page = client_->Get("/viewer/job-123");
  ASSERT_TRUE(page);
  if (!viewer_assets::kThreeVendored) {
    // A build without npm access: the page says so instead of failing in the
    // browser.
    EXPECT_EQ(page->status, 503);
    EXPECT_NE(page->body.find("without three.js"), std::string::npos);
    return;
  }
  EXPECT_EQ(page->status, 200);
  EXPECT_EQ(page->get_header_value("Content-Type"), "text/html; charset=utf-8");
  EXPECT_NE(page->get_header_value("Content-Security-Policy").find("default-src 'self'"), std::string::npos);
  EXPECT_NE(page->body.find("importmap"), std::string::npos);
  EXPECT_NE(page->body.find("/viewer/assets/viewer.js"), std::string::npos);
  // Nothing from another origin.
  EXPECT_EQ(page->body.find("http://"), std::string::npos);
  EXPECT_EQ(page->body.find("https://"), std::string::npos);

  // Walk the import graph from viewer.js; every module must be served as
  // JavaScript.
  std::set<std::string> seen;
  std::vector<std::string> pending = {"viewer.js"};
  while (!pending.empty()) {
    const std::string asset = pending.back();
    pending.pop_back();
    if (!seen.insert(asset).second) continue;
    auto res = client_->Get("/viewer/assets/" + asset);
    ASSERT_TRUE(res) << asset;
    ASSERT_EQ(res->status, 200) << asset;
    EXPECT_EQ(res->get_header_value("Content-Type"), "text/javascript; charset=utf-8") << asset;
    for (const std::string& specifier : Imports(res->body)) {
      pending.push_back(Resolve(specifier, asset));
    }
  }
  for (const char* expected : {"build/three.module.min.js", "controls/OrbitControls.js", "loaders/DRACOLoader.js",
                               "loaders/GLTFLoader.js", "utils/BufferGeometryUtils.js"}) {
    EXPECT_EQ(seen.count(expected), 1u) << expected;
  }
  // The Draco decoder the loader fetches from its decoder path.
  auto wasm = client_->Get("/viewer/assets/libs/draco/draco_decoder.wasm");
  ASSERT_TRUE(wasm);
  EXPECT_EQ(wasm->status, 200);
  EXPECT_EQ(wasm->get_header_value("Content-Type"), "application/wasm");
  EXPECT_EQ(wasm->body.substr(0, 4), std::string("\0asm", 4));
  auto wrapper = client_->Get("/viewer/assets/libs/draco/draco_wasm_wrapper.js");
  ASSERT_TRUE(wrapper);
  EXPECT_EQ(wrapper->status, 200);
}

TEST_F(ViewerTest, RefusesUnknownPathsAndRedirectsTheJobUrl) {
  for (const char* path : {"/viewer/assets/nope.js", "/viewer/assets/../viewer.cc", "/viewer/assets/viewer.html",
                           "/viewer/assets/%2e%2e/etc/passwd"}) {
    auto res = client_->Get(path);
    ASSERT_TRUE(res) << path;
    EXPECT_EQ(res->status, 404) << path;
  }
  auto redirect = client_->Get("/v1/jobs/abc_1/viewer");
  ASSERT_TRUE(redirect);
  EXPECT_EQ(redirect->status, 302);
  EXPECT_EQ(redirect->get_header_value("Location"), "/viewer/abc_1");
  std::string type, bytes;
  EXPECT_TRUE(FindViewerAsset("viewer.js", &type, &bytes));
  EXPECT_FALSE(bytes.empty());
  EXPECT_FALSE(FindViewerAsset("missing", &type, &bytes));
}

}  // namespace
}  // namespace rgbd::server
