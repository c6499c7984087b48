// The browser viewer of a job (issue 12), served by the HTTP gateway with no
// files outside the binary:
//   GET /viewer/{job}              the page (viewer/viewer.html; no token
//   needed: it holds no job
//                                  data; its script fetches the job with the
//                                  token from the URL fragment, #token=...)
//   GET /v1/jobs/{job}/viewer      302 to /viewer/{job}
//   GET /viewer/assets/{path}      viewer.js and the vendored three.js files
//   (viewer_assets.h)
// The page shows the enhanced mesh (mesh.glb or mesh.drc, Draco-decoded in the
// browser), a toggle to the depth-only mesh, the depth and colour trajectories
// and the report. docs/viewer.md.
#pragma once

#include <string>

namespace rgbd::server::http {
class HttpRouter;
}

namespace rgbd::server {

// The bytes and content type of an embedded asset; false when there is none of
// that path.
bool FindViewerAsset(const std::string& path, std::string* content_type, std::string* bytes);

void RegisterViewerRoutes(http::HttpRouter& router);

}  // namespace rgbd::server
