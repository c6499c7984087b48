// A sparse, voxel-hashed truncated signed distance volume (Curless & Levoy 1996; Nießner et al.
// 2013 voxel hashing): the depth model of the paper's pipeline.
//
// Space is split into blocks of kBlockSize^3 voxels; only blocks near observed surfaces are
// allocated, so memory grows with the observed surface, not the bounding box. Each voxel holds
// a TSDF value in [-1, 1] (units of the truncation distance), its weight, and a colour.
//
// Integration (Curless & Levoy's weighted running average, as in KinectFusion): every voxel of the
// blocks touched by the truncation band of the depth pixels is projected into the depth image
// (nearest pixel); with d the measured depth and z the voxel's depth in the camera,
//   sdf = d - z (projective distance along the optical axis), skipped when sdf < -truncation,
//   f = min(1, sdf / truncation),  w = weight_per_pixel (1 by default),
//   tsdf <- (tsdf * W + f * w) / (W + w),  colour likewise (only where |sdf| < truncation),
//   W <- min(W + w, max_weight).
// Blocks are allocated along each sampled pixel's ray over [d - truncation, d + truncation] and kept
// only if a voxel was updated, so memory is bounded by the observed surface (x its band).
//
// Thread safety: Integrate() and Raycast() parallelise internally; the object itself is not safe
// for concurrent calls (concurrent const calls are fine).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "common/geometry/camera.h"
#include "common/geometry/rigid3.h"

namespace rgbd {

struct TsdfOptions {
  double voxel_size = 0.01;       // voxel edge, metres
  double truncation = 0.04;       // truncation distance, metres (>= 2 voxels)
  double depth_min = 0.1;         // metres; nearer depth is not integrated
  double depth_max = 4.0;         // metres; further depth is not integrated
  float max_weight = 64.0f;       // running-average weight cap (lets the model adapt)
  int threads = 0;                // 0 = hardware concurrency
  // Additive: block allocation looks at every n-th depth pixel in x and y (1 = all pixels). A block
  // is 8 voxels wide, far more than the spacing of the sampled pixels at any usable depth.
  int allocation_pixel_stride = 4;
  // Additive: Raycast() marches coarse to fine. The pixels on a 2^levels grid march from their
  // 8x8 tile's near bound; each finer level's pixels start half a truncation before the nearest
  // hit of the 4 surrounding coarser pixels (from the tile's bound when one of them missed, or
  // when that start is behind a surface). 0 = every ray from its tile's bound (the reference
  // path). The hint can miss a surface nearer than all 4 coarse hits that none of them saw:
  // structures thinner than 2^levels pixels standing in front of a farther surface.
  int raycast_coarse_levels = 3;
  bool Check(std::string* why) const;
};

struct TsdfVoxel {
  float tsdf = 1.0f;              // signed distance / truncation, in [-1, 1]; positive in front
  float weight = 0.0f;            // 0 = never observed
  uint8_t b = 0, g = 0, r = 0;    // running-average colour
};

constexpr int kBlockSize = 8;     // voxels per block edge
constexpr int kBlockVoxels = kBlockSize * kBlockSize * kBlockSize;

struct TsdfBlock {
  Eigen::Vector3i block_index;            // block coordinates (voxel index / kBlockSize)
  std::array<TsdfVoxel, kBlockVoxels> voxels;  // x fastest, then y, then z
};

// What Raycast() predicts for a camera: the model's surface as the camera would see it.
struct RaycastResult {
  cv::Mat vertex_map;   // CV_32FC3, points in the camera frame (metres); NaN where no surface
  cv::Mat normal_map;   // CV_32FC3, unit normals in the camera frame; NaN where no surface
  cv::Mat color_map;    // CV_8UC3 BGR (empty when not requested)
};

class TsdfVolume {
 public:
  explicit TsdfVolume(TsdfOptions options);
  ~TsdfVolume();
  TsdfVolume(TsdfVolume&&) noexcept;
  TsdfVolume& operator=(TsdfVolume&&) noexcept;

  const TsdfOptions& options() const;

  // Fuses one depth image (metres, CV_32FC1, 0 or NaN = no measurement; undistorted, in the frame
  // of `camera`) and its registered colour (CV_8UC3 BGR, same size; may be empty) seen from
  // world_from_camera. `weight_per_pixel` (CV_32FC1, optional) scales each pixel's contribution
  // (the depth noise model's inverse variance, normalised); pixels with weight <= 0 are skipped.
  // A depth image of another type or size than `camera` says is ignored (nothing is integrated);
  // a colour or weight image of the wrong type or size is ignored. The camera's distortion is not
  // used (the depth must already be undistorted).
  void Integrate(const cv::Mat& depth_m, const cv::Mat& color_bgr, const PinholeCamera& camera,
                 const Rigid3d& world_from_camera, const cv::Mat& weight_per_pixel = cv::Mat());

  // Ray-casts the zero crossing for every pixel of `camera` (no distortion) from world_from_camera.
  // Each ray starts at the nearest allocated near-surface block of its 8x8 pixel tile (never before
  // depth_min), skips empty 32^3-voxel regions and unallocated blocks, steps by
  // max(voxel, 0.8 * tsdf * truncation) through observed space and stops at the first +/- crossing
  // (a ray entering negative space from unobserved space stops with no surface). The crossing is
  // refined on the trilinear TSDF (one regula falsi step); the normal is the normalised gradient
  // of the trilinear interpolant there, pointing towards the camera side (free space).
  // vertex_map and normal_map are in the CAMERA frame (vertex = ray * depth, z = depth along the
  // optical axis); both are NaN where there is no surface or where the 8 voxels around the
  // crossing are not all observed. color_map (with_color) is the trilinear voxel colour, BGR.
  RaycastResult Raycast(const PinholeCamera& camera, const Rigid3d& world_from_camera,
                        bool with_color = false) const;

  size_t num_blocks() const;
  size_t memory_bytes() const;
  // Calls `visit` for every allocated block (in no particular order).
  void ForEachBlock(const std::function<void(const TsdfBlock&)>& visit) const;
  // The voxel at a global voxel index, or nullptr when its block is not allocated.
  const TsdfVoxel* FindVoxel(const Eigen::Vector3i& voxel_index) const;
  // World position of a voxel's centre: voxel_index * voxel_size (voxel i is centred on i * voxel_size,
  // so the voxel grid's sample points are the integer multiples of the voxel size).
  Eigen::Vector3d VoxelCenter(const Eigen::Vector3i& voxel_index) const;

  // Additions to the original contract (all additive):
  // The block at a block index, or nullptr when it is not allocated.
  const TsdfBlock* FindBlock(const Eigen::Vector3i& block_index) const;
  // The voxel index whose centre is nearest to a world point (metres).
  Eigen::Vector3i VoxelIndexOf(const Eigen::Vector3d& point_in_world) const;
  // Trilinear interpolation of the TSDF (in [-1, 1], units of the truncation) at a world point;
  // false when one of the 8 surrounding voxels is unallocated or unobserved (weight 0).
  bool InterpolateTsdf(const Eigen::Vector3d& point_in_world, float* tsdf) const;
  // The block at block_index, allocated (all voxels unobserved: tsdf 1, weight 0) when missing.
  // For writers other than Integrate(): analytic SDFs in tests, geometry from other sources.
  TsdfBlock& AllocateBlock(const Eigen::Vector3i& block_index);
  // Number of frames integrated so far.
  int num_integrated_frames() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rgbd
