#include "server/api/viewer.h"

#include <cstring>

#include "absl/strings/str_cat.h"
#include "server/api/viewer_assets.h"
#include "server/http/http_server.h"

namespace rgbd::server {
namespace {

const viewer_assets::Asset* Find(const std::string& path) {
  for (size_t i = 0; i < viewer_assets::kAssetCount; ++i) {
    if (path == viewer_assets::kAssets[i].path) return &viewer_assets::kAssets[i];
  }
  return nullptr;
}

// Scripts only from this server; the inline import map is the one inline
// script. WebAssembly compilation (the Draco decoder) and the loader's blob:
// workers must be allowed explicitly.
constexpr const char* kContentSecurityPolicy =
    "default-src 'self'; script-src 'self' 'unsafe-inline' 'wasm-unsafe-eval'; "
    "worker-src 'self' blob:; connect-src 'self' blob:; img-src 'self' data: "
    "blob:; "
    "style-src 'self' 'unsafe-inline'; object-src 'none'; base-uri 'none'; "
    "frame-ancestors 'none'";

constexpr const char* kNotVendoredPage =
    "<!doctype html><html><head><meta charset=\"utf-8\"><title>rgbd "
    "viewer</title></head><body>"
    "<p>This rgbd-server was built without three.js (the build could not fetch "
    "it from the npm "
    "registry), so the viewer is unavailable. Rebuild with network access to "
    "the npm registry, "
    "or set RGBD_THREE_TGZ to the three package tarball when "
    "configuring.</p></body></html>";

}  // namespace

bool FindViewerAsset(const std::string& path, std::string* content_type, std::string* bytes) {
  const viewer_assets::Asset* asset = Find(path);
  if (asset == nullptr) return false;
  *content_type = asset->content_type;
  bytes->assign(asset->data, asset->size);
  return true;
}

void RegisterViewerRoutes(http::HttpRouter& router) {
  router.Get(R"(/viewer/([A-Za-z0-9_-]+))", [](const http::HttpRequest&, http::HttpResponse& res) {
    res.SetHeader("Content-Security-Policy", kContentSecurityPolicy);
    res.SetHeader("Cache-Control", "no-cache");
    const viewer_assets::Asset* page = Find("viewer.html");
    if (!viewer_assets::kThreeVendored || page == nullptr) {
      res.status = 503;
      res.SetContent(kNotVendoredPage, "text/html; charset=utf-8");
      return;
    }
    res.SetContent(std::string(page->data, page->size), page->content_type);
  });
  router.Get(R"(/v1/jobs/([A-Za-z0-9_-]+)/viewer)", [](const http::HttpRequest& req, http::HttpResponse& res) {
    res.status = 302;
    res.SetHeader("Location", absl::StrCat("/viewer/", req.matches[1]));
  });
  // Paths are looked up in the embedded table only (no file system), so ".."
  // leads nowhere.
  router.Get(R"(/viewer/assets/([A-Za-z0-9_./-]+))", [](const http::HttpRequest& req, http::HttpResponse& res) {
    const viewer_assets::Asset* asset = Find(req.matches[1]);
    if (asset == nullptr || std::strcmp(asset->path, "viewer.html") == 0) {
      res.status = 404;
      res.SetContent("no such viewer asset\n", "text/plain");
      return;
    }
    res.SetHeader("Cache-Control", "public, max-age=3600");
    res.SetHeader("X-Content-Type-Options", "nosniff");
    res.SetContent(std::string(asset->data, asset->size), asset->content_type);
  });
}

}  // namespace rgbd::server
