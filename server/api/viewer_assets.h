// The viewer's static files compiled into the server (generated at configure
// time into the build directory by server/api/viewer/embed_assets.py):
// viewer.html, viewer.js and the pinned three.js files (three.module.min.js,
// OrbitControls, DRACOLoader, GLTFLoader and its BufferGeometryUtils, the Draco
// WebAssembly decoder, three's licence).
#pragma once

#include <cstddef>

namespace rgbd::server::viewer_assets {

struct Asset {
  const char* path;  // under /viewer/assets/, e.g. "loaders/DRACOLoader.js"
  const char* content_type;
  const char* data;
  size_t size;
};

extern const Asset kAssets[];
extern const size_t kAssetCount;
extern const char kThreeVersion[];
// False when the build could not get three.js from npm (the page then says so).
extern const bool kThreeVendored;

}  // namespace rgbd::server::viewer_assets
