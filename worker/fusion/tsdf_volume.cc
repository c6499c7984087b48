#include "worker/fusion/tsdf_volume.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include "worker/fusion/internal/block_hash.h"
#include "worker/fusion/internal/parallel_for.h"

namespace rgbd {
namespace {

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

// floor() without a libm call (x86-64 baseline has no SSE4.1 round instruction).
inline int FloorToInt(float value) {
  const int truncated = static_cast<int>(value);
  return truncated - (value < static_cast<float>(truncated) ? 1 : 0);
}

inline int LocalIndex(int x, int y, int z) {
  return (x & (kBlockSize - 1)) + kBlockSize * ((y & (kBlockSize - 1)) + kBlockSize * (z & (kBlockSize - 1)));
}

// Arithmetic shift = floor division by 8 for negative voxel indices too.
inline int BlockOf(int voxel) { return voxel >> 3; }

// TSDF values at or above this are free space beyond the truncation band.
constexpr float kFreeSpace = 0.999f;

// The raycast's coarse occupancy level: regions of 4^3 blocks (32^3 voxels).
constexpr int kRegionShift = 5;

// A small direct-mapped cache of block lookups (including misses) for one ray-casting thread:
// neighbouring rays visit the same few blocks, so most lookups avoid the hash map's cache misses.
struct BlockCache {
  static constexpr int kSize = 256;
  struct Entry {
    uint64_t key = ~uint64_t{0};
    const TsdfBlock* block = nullptr;
  };
  Entry entries[kSize];
  static int SlotOf(int bx, int by, int bz) {
    return static_cast<int>((static_cast<unsigned>(bx) * 73856093u ^ static_cast<unsigned>(by) * 19349663u ^
                             static_cast<unsigned>(bz) * 83492791u) & (kSize - 1));
  }
};

}  // namespace

bool TsdfOptions::Check(std::string* why) const {
  std::ostringstream error;
  if (!(voxel_size > 0.0)) error << "voxel_size must be > 0; ";
  if (!(truncation >= 2.0 * voxel_size)) error << "truncation must be >= 2 voxels; ";
  if (!(depth_min >= 0.0 && depth_max > depth_min)) error << "need 0 <= depth_min < depth_max; ";
  if (!(max_weight > 0.0f)) error << "max_weight must be > 0; ";
  if (threads < 0) error << "threads must be >= 0; ";
  if (allocation_pixel_stride < 1) error << "allocation_pixel_stride must be >= 1; ";
  if (raycast_coarse_levels < 0 || raycast_coarse_levels > 6) {
    error << "raycast_coarse_levels must be in [0, 6]; ";
  }
  if (why != nullptr) *why = error.str();
  return error.str().empty();
}

struct TsdfVolume::Impl {
  explicit Impl(TsdfOptions opts)
      : options(opts),
        threads(internal::ResolveThreads(opts.threads)),
        voxel(static_cast<float>(opts.voxel_size)),
        inv_voxel(static_cast<float>(1.0 / opts.voxel_size)),
        truncation(static_cast<float>(opts.truncation)) {}

  const TsdfBlock* Block(int bx, int by, int bz) const {
    const int32_t slot = index.Find(internal::PackBlockKey(bx, by, bz));
    return slot < 0 ? nullptr : blocks[slot].get();
  }
  // Block() through a thread's cache (cache may be nullptr).
  const TsdfBlock* Block(int bx, int by, int bz, BlockCache* cache) const {
    if (cache == nullptr) return Block(bx, by, bz);
    const uint64_t key = internal::PackBlockKey(bx, by, bz);
    BlockCache::Entry& entry = cache->entries[BlockCache::SlotOf(bx, by, bz)];
    if (entry.key != key) {
      const int32_t slot = index.Find(key);
      entry.block = slot < 0 ? nullptr : blocks[slot].get();
      entry.key = key;
    }
    return entry.block;
  }
  const TsdfVoxel* Voxel(int x, int y, int z) const {
    const TsdfBlock* block = Block(BlockOf(x), BlockOf(y), BlockOf(z));
    return block == nullptr ? nullptr : &block->voxels[LocalIndex(x, y, z)];
  }

  // Trilinear interpolation at a world point given in voxel units (p / voxel_size). Returns false
  // when a corner is missing or unobserved. Optionally returns the gradient (per voxel unit) and
  // the interpolated colour (B, G, R).
  bool Trilinear(const Eigen::Vector3f& p, float* value, Eigen::Vector3f* gradient,
                 Eigen::Vector3f* color, BlockCache* cache = nullptr) const;

  std::unique_ptr<TsdfBlock> TakeFreshBlock(const Eigen::Vector3i& block_index) {
    std::unique_ptr<TsdfBlock> block;
    if (!spare.empty()) {
      block = std::move(spare.back());
      spare.pop_back();
    } else {
      block = std::make_unique<TsdfBlock>();
    }
    block->block_index = block_index;
    block->voxels.fill(TsdfVoxel{});
    return block;
  }

  // Adds a block to the index and the occupancy regions; returns it.
  TsdfBlock& Adopt(std::unique_ptr<TsdfBlock> block, bool in_band) {
    near_surface.push_back(in_band ? 1 : 0);
    index.Insert(internal::PackBlockKey(block->block_index), static_cast<int32_t>(blocks.size()));
    const Eigen::Vector3i region =
        (block->block_index * kBlockSize).unaryExpr([](int voxel) { return voxel >> kRegionShift; });
    regions.Insert(internal::PackBlockKey(region), 1);
    blocks.push_back(std::move(block));
    return *blocks.back();
  }

  TsdfOptions options;
  int threads = 1;
  float voxel = 0.01f;
  float inv_voxel = 100.0f;
  float truncation = 0.04f;
  std::vector<std::unique_ptr<TsdfBlock>> blocks;
  internal::KeyIndexMap index{4096};
  internal::KeyIndexMap regions{256};                 // regions holding at least one block
  // Per block (same order as `blocks`): 1 once any voxel had a TSDF below kFreeSpace, i.e. the
  // block may hold a surface; blocks of pure free space (all +1) cannot stop a ray.
  std::vector<uint8_t> near_surface;
  internal::KeyIndexMap touched{4096};                // scratch: blocks touched by one frame
  std::vector<std::unique_ptr<TsdfBlock>> spare;      // recycled blocks that stayed unobserved
  int frames = 0;
};

bool TsdfVolume::Impl::Trilinear(const Eigen::Vector3f& p, float* value, Eigen::Vector3f* gradient,
                                 Eigen::Vector3f* color, BlockCache* cache) const {
  const int x0 = FloorToInt(p.x()), y0 = FloorToInt(p.y()), z0 = FloorToInt(p.z());
  const float fx = p.x() - x0, fy = p.y() - y0, fz = p.z() - z0;
  // Up to 8 distinct blocks; the corners leave the first block only along axes where the base
  // voxel sits on the block's last layer.
  const int bx[2] = {BlockOf(x0), BlockOf(x0 + 1)};
  const int by[2] = {BlockOf(y0), BlockOf(y0 + 1)};
  const int bz[2] = {BlockOf(z0), BlockOf(z0 + 1)};
  const TsdfBlock* first = Block(bx[0], by[0], bz[0], cache);
  const bool same = bx[0] == bx[1] && by[0] == by[1] && bz[0] == bz[1];
  float values[8];
  const TsdfVoxel* voxels[8];
  for (int corner = 0; corner < 8; ++corner) {
    const int dx = corner & 1, dy = (corner >> 1) & 1, dz = (corner >> 2) & 1;
    const TsdfBlock* block = first;
    if (!same && (dx || dy || dz)) {
      if (bx[dx] == bx[0] && by[dy] == by[0] && bz[dz] == bz[0]) {
        block = first;
      } else {
        block = Block(bx[dx], by[dy], bz[dz], cache);
      }
    }
    if (block == nullptr) return false;
    const TsdfVoxel& voxel_ref = block->voxels[LocalIndex(x0 + dx, y0 + dy, z0 + dz)];
    if (voxel_ref.weight <= 0.0f) return false;
    voxels[corner] = &voxel_ref;
    values[corner] = voxel_ref.tsdf;
  }
  // Interpolate along x, then y, then z.
  const float c00 = values[0] + fx * (values[1] - values[0]);
  const float c10 = values[2] + fx * (values[3] - values[2]);
  const float c01 = values[4] + fx * (values[5] - values[4]);
  const float c11 = values[6] + fx * (values[7] - values[6]);
  const float c0 = c00 + fy * (c10 - c00);
  const float c1 = c01 + fy * (c11 - c01);
  *value = c0 + fz * (c1 - c0);
  if (gradient != nullptr) {
    // Exact gradient of the trilinear interpolant (a one-voxel central difference at p).
    const float dx00 = values[1] - values[0], dx10 = values[3] - values[2];
    const float dx01 = values[5] - values[4], dx11 = values[7] - values[6];
    const float gx = (1 - fz) * ((1 - fy) * dx00 + fy * dx10) + fz * ((1 - fy) * dx01 + fy * dx11);
    const float gy = (1 - fz) * (c10 - c00) + fz * (c11 - c01);
    const float gz = c1 - c0;
    *gradient = Eigen::Vector3f(gx, gy, gz);
  }
  if (color != nullptr) {
    Eigen::Vector3f sum = Eigen::Vector3f::Zero();
    for (int corner = 0; corner < 8; ++corner) {
      const float wx = (corner & 1) ? fx : 1 - fx;
      const float wy = ((corner >> 1) & 1) ? fy : 1 - fy;
      const float wz = ((corner >> 2) & 1) ? fz : 1 - fz;
      const TsdfVoxel& v = *voxels[corner];
      sum += (wx * wy * wz) * Eigen::Vector3f(v.b, v.g, v.r);
    }
    *color = sum;
  }
  return true;
}

TsdfVolume::TsdfVolume(TsdfOptions options) : impl_(std::make_unique<Impl>(options)) {}
TsdfVolume::~TsdfVolume() = default;
TsdfVolume::TsdfVolume(TsdfVolume&&) noexcept = default;
TsdfVolume& TsdfVolume::operator=(TsdfVolume&&) noexcept = default;

const TsdfOptions& TsdfVolume::options() const { return impl_->options; }

void TsdfVolume::Integrate(const cv::Mat& depth_m, const cv::Mat& color_bgr,
                           const PinholeCamera& camera, const Rigid3d& world_from_camera,
                           const cv::Mat& weight_per_pixel) {
  Impl& impl = *impl_;
  // Malformed input is a programmer error of the caller; it integrates nothing (documented).
  if (depth_m.empty() || depth_m.type() != CV_32FC1 || depth_m.cols != camera.width ||
      depth_m.rows != camera.height) {
    return;
  }
  const bool use_color = !color_bgr.empty() && color_bgr.type() == CV_8UC3 &&
                         color_bgr.size() == depth_m.size();
  const bool use_weight = !weight_per_pixel.empty() && weight_per_pixel.type() == CV_32FC1 &&
                          weight_per_pixel.size() == depth_m.size();
  const int width = camera.width, height = camera.height;
  const float fx = static_cast<float>(camera.fx), fy = static_cast<float>(camera.fy);
  const float cx = static_cast<float>(camera.cx), cy = static_cast<float>(camera.cy);
  const float depth_min = static_cast<float>(impl.options.depth_min);
  const float depth_max = static_cast<float>(impl.options.depth_max);
  const float truncation = impl.truncation;
  const float voxel = impl.voxel;
  const float block_length = voxel * kBlockSize;
  const float inv_block_length = 1.0f / block_length;

  const Eigen::Matrix3f world_R_camera = world_from_camera.linear().cast<float>();
  const Eigen::Vector3f camera_in_world = world_from_camera.translation().cast<float>();

  // 1. Blocks touched by the truncation band [d - truncation, d + truncation] along each sampled
  //    pixel's ray.
  const int stride = impl.options.allocation_pixel_stride;
  const int sample_rows = (height + stride - 1) / stride;
  std::vector<std::vector<uint64_t>> keys_per_worker(impl.threads);
  const float band_step = 0.5f * std::min(block_length, truncation);
  const int band_samples = static_cast<int>(std::ceil(2.0f * truncation / band_step)) + 1;
  internal::ParallelFor(sample_rows, impl.threads, 8, [&](int begin, int end, int worker) {
    std::vector<uint64_t>& keys = keys_per_worker[worker];
    uint64_t last_key = internal::KeyIndexMap::kEmpty;
    for (int row = begin; row < end; ++row) {
      const int v = row * stride;
      const float* depth_row = depth_m.ptr<float>(v);
      for (int u = 0; u < width; u += stride) {
        const float d = depth_row[u];
        if (!(d >= depth_min && d <= depth_max)) continue;
        const Eigen::Vector3f ray_in_camera((u - cx) / fx, (v - cy) / fy, 1.0f);
        const Eigen::Vector3f direction = (world_R_camera * ray_in_camera).normalized();
        const Eigen::Vector3f surface = camera_in_world + world_R_camera * (ray_in_camera * d);
        for (int sample = 0; sample < band_samples; ++sample) {
          const float s = std::min(-truncation + sample * band_step, truncation);
          const Eigen::Vector3f point = (surface + s * direction) * inv_block_length;
          const uint64_t key = internal::PackBlockKey(FloorToInt(point.x()), FloorToInt(point.y()),
                                                      FloorToInt(point.z()));
          if (key != last_key) {
            keys.push_back(key);
            last_key = key;
          }
        }
      }
    }
  });

  // Unique touched blocks: existing ones and fresh ones (allocated now, kept only if observed).
  struct WorkItem {
    TsdfBlock* block;
    bool fresh;
    int32_t slot;  // index in impl.blocks, -1 for fresh blocks
  };
  std::vector<WorkItem> work;
  std::vector<std::unique_ptr<TsdfBlock>> fresh_blocks;
  size_t total_keys = 0;
  for (const auto& keys : keys_per_worker) total_keys += keys.size();
  impl.touched.Clear();
  impl.touched.Reserve(total_keys);
  for (const auto& keys : keys_per_worker) {
    for (const uint64_t key : keys) {
      const int32_t before = static_cast<int32_t>(impl.touched.size());
      if (impl.touched.Insert(key, before) != before) continue;  // already listed
      const int32_t slot = impl.index.Find(key);
      if (slot >= 0) {
        work.push_back({impl.blocks[slot].get(), false, slot});
      } else {
        constexpr int64_t kOffset = int64_t{1} << 20;
        constexpr uint64_t kMask = (uint64_t{1} << 21) - 1;
        const Eigen::Vector3i block_index(static_cast<int>(static_cast<int64_t>(key & kMask) - kOffset),
                                          static_cast<int>(static_cast<int64_t>((key >> 21) & kMask) - kOffset),
                                          static_cast<int>(static_cast<int64_t>((key >> 42) & kMask) - kOffset));
        fresh_blocks.push_back(impl.TakeFreshBlock(block_index));
        work.push_back({fresh_blocks.back().get(), true, -1});
      }
    }
  }

  // 2. Project every voxel of the touched blocks into the depth image and update it with the
  //    Curless & Levoy weighted running average.
  const Eigen::Matrix3f camera_R_world = world_R_camera.transpose();
  const Eigen::Vector3f camera_t_world = -(camera_R_world * camera_in_world);
  const Eigen::Vector3f step_x = camera_R_world.col(0) * voxel;
  const float inv_truncation = 1.0f / truncation;
  const float max_weight = impl.options.max_weight;
  const float max_u = width - 0.5f, max_v = height - 0.5f;
  const float min_z = std::max(1e-3f, depth_min * 0.5f);
  std::vector<uint8_t> updated(work.size(), 0), band(work.size(), 0);
  internal::ParallelFor(static_cast<int>(work.size()), impl.threads, 16,
                        [&](int begin, int end, int) {
    for (int item = begin; item < end; ++item) {
      TsdfBlock& block = *work[item].block;
      const Eigen::Vector3i base = block.block_index * kBlockSize;
      bool any = false, in_band = false;
      for (int z = 0; z < kBlockSize; ++z) {
        for (int y = 0; y < kBlockSize; ++y) {
          const Eigen::Vector3f row_start_world =
              Eigen::Vector3f(base.x(), base.y() + y, base.z() + z) * voxel;
          Eigen::Vector3f point = camera_R_world * row_start_world + camera_t_world;
          TsdfVoxel* voxel_row = &block.voxels[kBlockSize * (y + kBlockSize * z)];
          for (int x = 0; x < kBlockSize; ++x, point += step_x) {
            const float pz = point.z();
            if (pz < min_z) continue;
            const float inv_z = 1.0f / pz;
            const float u = fx * point.x() * inv_z + cx;
            const float v = fy * point.y() * inv_z + cy;
            if (!(u >= -0.5f && u < max_u && v >= -0.5f && v < max_v)) continue;
            const int ui = static_cast<int>(u + 0.5f), vi = static_cast<int>(v + 0.5f);
            const float d = depth_m.ptr<float>(vi)[ui];
            if (!(d >= depth_min && d <= depth_max)) continue;
            const float sdf = d - pz;
            if (sdf < -truncation) continue;  // occluded: behind the observed surface
            float w_new = 1.0f;
            if (use_weight) {
              w_new = weight_per_pixel.ptr<float>(vi)[ui];
              if (!(w_new > 0.0f)) continue;
            }
            const float f = std::min(1.0f, sdf * inv_truncation);
            TsdfVoxel& voxel_ref = voxel_row[x];
            const float w_old = voxel_ref.weight;
            const float w_sum = w_old + w_new;
            const float inv_sum = 1.0f / w_sum;
            voxel_ref.tsdf = (voxel_ref.tsdf * w_old + f * w_new) * inv_sum;
            if (use_color && sdf < truncation) {
              const cv::Vec3b c = color_bgr.ptr<cv::Vec3b>(vi)[ui];
              voxel_ref.b = static_cast<uint8_t>((voxel_ref.b * w_old + c[0] * w_new) * inv_sum + 0.5f);
              voxel_ref.g = static_cast<uint8_t>((voxel_ref.g * w_old + c[1] * w_new) * inv_sum + 0.5f);
              voxel_ref.r = static_cast<uint8_t>((voxel_ref.r * w_old + c[2] * w_new) * inv_sum + 0.5f);
            }
            voxel_ref.weight = std::min(w_sum, max_weight);
            any = true;
            in_band |= voxel_ref.tsdf < kFreeSpace;
          }
        }
      }
      updated[item] = any ? 1 : 0;
      band[item] = in_band ? 1 : 0;
    }
  });

  // 3. Keep the fresh blocks that received a measurement; recycle the others.
  size_t fresh_position = 0;
  for (size_t item = 0; item < work.size(); ++item) {
    if (!work[item].fresh) {
      impl.near_surface[work[item].slot] |= band[item];
      continue;
    }
    std::unique_ptr<TsdfBlock>& block = fresh_blocks[fresh_position++];
    if (updated[item]) {
      impl.Adopt(std::move(block), band[item] != 0);
    } else {
      impl.spare.push_back(std::move(block));
    }
  }
  ++impl.frames;
}

RaycastResult TsdfVolume::Raycast(const PinholeCamera& camera, const Rigid3d& world_from_camera,
                                  bool with_color) const {
  const Impl& impl = *impl_;
  const int width = camera.width, height = camera.height;
  RaycastResult result;
  result.vertex_map = cv::Mat(height, width, CV_32FC3, cv::Scalar::all(kNaN));
  result.normal_map = cv::Mat(height, width, CV_32FC3, cv::Scalar::all(kNaN));
  if (with_color) result.color_map = cv::Mat(height, width, CV_8UC3, cv::Scalar::all(0));
  if (impl.blocks.empty() || width <= 0 || height <= 0) return result;

  const float fx = static_cast<float>(camera.fx), fy = static_cast<float>(camera.fy);
  const float cx = static_cast<float>(camera.cx), cy = static_cast<float>(camera.cy);
  const float voxel = impl.voxel, inv_voxel = impl.inv_voxel, truncation = impl.truncation;
  const float depth_min = static_cast<float>(impl.options.depth_min);
  const float depth_max = static_cast<float>(impl.options.depth_max);
  const Eigen::Matrix3f world_R_camera = world_from_camera.linear().cast<float>();
  const Eigen::Vector3f camera_in_world = world_from_camera.translation().cast<float>();
  const Eigen::Matrix3f camera_R_world = world_R_camera.transpose();
  const Eigen::Vector3f camera_t_world = -(camera_R_world * camera_in_world);

  // 1. Depth range per 8x8 pixel tile from the blocks' bounding boxes (a conservative bound of
  //    where along each ray an allocated block, and hence a surface, can be). A block's box is
  //    widened by one voxel: the interpolation stencil reaches that far beyond its voxel centres.
  constexpr int kTile = 8;
  const int tiles_x = (width + kTile - 1) / kTile, tiles_y = (height + kTile - 1) / kTile;
  const int num_tiles = tiles_x * tiles_y;
  std::vector<std::vector<float>> near_per_worker(impl.threads), far_per_worker(impl.threads);
  internal::ParallelFor(static_cast<int>(impl.blocks.size()), impl.threads, 256,
                        [&](int begin, int end, int worker) {
    std::vector<float>& near = near_per_worker[worker];
    std::vector<float>& far = far_per_worker[worker];
    if (near.empty()) {
      near.assign(num_tiles, std::numeric_limits<float>::infinity());
      far.assign(num_tiles, 0.0f);
    }
    for (int i = begin; i < end; ++i) {
      if (!impl.near_surface[i]) continue;  // free space only: no ray can stop in it
      const Eigen::Vector3f lo =
          (impl.blocks[i]->block_index.cast<float>() * kBlockSize - Eigen::Vector3f::Constant(1.0f)) * voxel;
      const float size = (kBlockSize + 1) * voxel;
      // Axis-aligned bounds of the box in the camera frame, clipped to z >= depth_min (rays
      // start there); x/z and y/z over that range are extreme at its z ends.
      Eigen::Vector3f c_min = Eigen::Vector3f::Constant(std::numeric_limits<float>::infinity());
      Eigen::Vector3f c_max = -c_min;
      for (int corner = 0; corner < 8; ++corner) {
        const Eigen::Vector3f corner_world =
            lo + size * Eigen::Vector3f(corner & 1, (corner >> 1) & 1, (corner >> 2) & 1);
        const Eigen::Vector3f c = camera_R_world * corner_world + camera_t_world;
        c_min = c_min.cwiseMin(c);
        c_max = c_max.cwiseMax(c);
      }
      const float z_far = c_max.z();
      if (z_far < depth_min) continue;
      const float z_near = std::max(c_min.z(), std::max(depth_min, 1e-3f));
      const float x_min = std::min(c_min.x() / z_near, c_min.x() / z_far);
      const float x_max = std::max(c_max.x() / z_near, c_max.x() / z_far);
      const float y_min = std::min(c_min.y() / z_near, c_min.y() / z_far);
      const float y_max = std::max(c_max.y() / z_near, c_max.y() / z_far);
      const float u_min = fx * x_min + cx, u_max = fx * x_max + cx;
      const float v_min = fy * y_min + cy, v_max = fy * y_max + cy;
      if (u_max < -0.5f || v_max < -0.5f || u_min > width - 0.5f || v_min > height - 0.5f) continue;
      const int tx0 = std::max(0, static_cast<int>(std::floor((u_min + 0.5f) / kTile)));
      const int tx1 = std::min(tiles_x - 1, static_cast<int>(std::floor((u_max + 0.5f) / kTile)));
      const int ty0 = std::max(0, static_cast<int>(std::floor((v_min + 0.5f) / kTile)));
      const int ty1 = std::min(tiles_y - 1, static_cast<int>(std::floor((v_max + 0.5f) / kTile)));
      for (int ty = ty0; ty <= ty1; ++ty) {
        for (int tx = tx0; tx <= tx1; ++tx) {
          const int tile = ty * tiles_x + tx;
          near[tile] = std::min(near[tile], z_near);
          far[tile] = std::max(far[tile], z_far);
        }
      }
    }
  });
  std::vector<float> tile_near(num_tiles, std::numeric_limits<float>::infinity());
  std::vector<float> tile_far(num_tiles, 0.0f);
  for (int worker = 0; worker < impl.threads; ++worker) {
    if (near_per_worker[worker].empty()) continue;
    for (int tile = 0; tile < num_tiles; ++tile) {
      tile_near[tile] = std::min(tile_near[tile], near_per_worker[worker][tile]);
      tile_far[tile] = std::max(tile_far[tile], far_per_worker[worker][tile]);
    }
  }

  // 2. March the rays in depth units t (point = camera centre + ray * t, ray.z = 1), coarse to
  //    fine: the pixels on a (1 << levels)-pixel grid start at their tile's near bound; each finer
  //    level's pixels start half a truncation before the nearest hit of the 4 surrounding pixels
  //    of the coarser grid (the tile's near bound when one of those missed), and restart from the
  //    tile's bound when that start lies behind a surface.
  const float far_limit = depth_max + truncation;
  const Eigen::Vector3f origin = camera_in_world * inv_voxel;  // camera centre, voxel units
  const float hint_margin = 0.5f * truncation;
  std::vector<float> hit_depth(static_cast<size_t>(width) * height, kNaN);
  struct ProbeCache {
    uint64_t block_key = internal::KeyIndexMap::kEmpty;
    const TsdfBlock* block = nullptr;
    uint64_t region_key = internal::KeyIndexMap::kEmpty;
    bool region_occupied = false;
    BlockCache blocks;
  };
  // Marches one ray from t to t_end; on a hit writes the pixel's outputs and returns true.
  // *started_behind: the first observed probe was already negative (the start lies behind or
  // inside a surface).
  auto cast = [&](ProbeCache& cache, int u, int v, float t, float t_end, bool* started_behind) {
    *started_behind = false;
    const Eigen::Vector3f ray_in_camera((u - cx) / fx, (v - cy) / fy, 1.0f);
    const float inv_ray_length = 1.0f / ray_in_camera.norm();
    // Ray in voxel units: p(t) = origin + direction * t.
    const Eigen::Vector3f direction = (world_R_camera * ray_in_camera) * inv_voxel;
    const float fine_step = voxel * inv_ray_length;
    // Where the ray leaves the axis-aligned cell [lo, lo + size)^3 (voxel units), a little past.
    auto exit_t = [&](const Eigen::Vector3f& lo, float size, float t_now) {
      float t_exit = std::numeric_limits<float>::infinity();
      for (int axis = 0; axis < 3; ++axis) {
        const float d = direction[axis];
        if (d > 1e-9f) {
          t_exit = std::min(t_exit, (lo[axis] + size - origin[axis]) / d);
        } else if (d < -1e-9f) {
          t_exit = std::min(t_exit, (lo[axis] - origin[axis]) / d);
        }
      }
      return std::max(t_exit, t_now) + 0.01f * fine_step;
    };
    bool previous_valid = false, any_valid = false;
    float previous_t = 0.0f;
    bool hit = false;
    float t_hit = 0.0f;
    Eigen::Vector3f gradient = Eigen::Vector3f::Zero(), color = Eigen::Vector3f::Zero();
    while (t < t_end) {
      const Eigen::Vector3f p = origin + direction * t;
      const int x = FloorToInt(p.x() + 0.5f), y = FloorToInt(p.y() + 0.5f), z = FloorToInt(p.z() + 0.5f);
      // Empty space is skipped a whole region (32^3 voxels) or block at a time.
      const int rx = x >> kRegionShift, ry = y >> kRegionShift, rz = z >> kRegionShift;
      const uint64_t region_key = internal::PackBlockKey(rx, ry, rz);
      if (region_key != cache.region_key) {
        cache.region_occupied = impl.regions.Find(region_key) >= 0;
        cache.region_key = region_key;
      }
      if (!cache.region_occupied) {
        previous_valid = false;
        constexpr float kRegionVoxels = static_cast<float>(1 << kRegionShift);
        t = exit_t(Eigen::Vector3f(rx, ry, rz) * kRegionVoxels - Eigen::Vector3f::Constant(0.5f),
                   kRegionVoxels, t);
        continue;
      }
      const int bx = BlockOf(x), by = BlockOf(y), bz = BlockOf(z);
      const uint64_t key = internal::PackBlockKey(bx, by, bz);
      if (key != cache.block_key) {
        cache.block = impl.Block(bx, by, bz, &cache.blocks);
        cache.block_key = key;
      }
      if (cache.block == nullptr) {
        previous_valid = false;
        t = exit_t(Eigen::Vector3f(bx, by, bz) * kBlockSize - Eigen::Vector3f::Constant(0.5f),
                   static_cast<float>(kBlockSize), t);
        continue;
      }
      const TsdfVoxel& voxel_ref = cache.block->voxels[LocalIndex(x, y, z)];
      if (voxel_ref.weight <= 0.0f) {
        // Unobserved voxels of an allocated block lie behind surfaces (or beyond the image).
        previous_valid = false;
        t += 0.5f * truncation * inv_ray_length;
        continue;
      }
      const float f = voxel_ref.tsdf;
      if (f < 0.0f) {
        if (!previous_valid) {  // entered the surface from behind or from unknown space
          *started_behind = !any_valid;
          break;
        }
        // Zero crossing between previous_t and t: refine by regula falsi on the trilinear TSDF.
        // Bracket the crossing with valid trilinear values: t_b at (or just past) the negative
        // probe, t_a stepping back from it towards the last positive probe. A gap of unobserved
        // voxels leaves the pixel NaN (the edge of the observed space).
        float t_b = t, f_b = 0.0f;
        bool have_b = false;
        for (int attempt = 0; attempt < 3 && !have_b; ++attempt) {
          have_b = impl.Trilinear(origin + direction * t_b, &f_b, nullptr, nullptr, &cache.blocks) && f_b <= 0.0f;
          if (!have_b) t_b += 0.5f * fine_step;
        }
        if (!have_b) break;
        float t_a = t_b, f_a = 0.0f;
        bool have_a = false;
        // The nearest-voxel probe can be positive where the trilinear value already is not, so
        // the search may go back past the last probe, by up to one truncation distance.
        const float t_stop = previous_t - truncation * inv_ray_length;
        for (float t_try = t_b - fine_step; t_try >= t_stop; t_try -= fine_step) {
          float value;
          if (!impl.Trilinear(origin + direction * t_try, &value, nullptr, nullptr, &cache.blocks)) break;
          if (value > 0.0f) {
            t_a = t_try;
            f_a = value;
            have_a = true;
            break;
          }
          t_b = t_try;
          f_b = value;
        }
        if (!have_a) break;
        // One regula falsi step on the trilinear TSDF; that evaluation also gives the normal
        // and colour (a fraction of a voxel from the final point), then the final linear
        // interpolation gives the vertex.
        float t_star = t_a + (t_b - t_a) * f_a / (f_a - f_b);
        float value;
        if (!impl.Trilinear(origin + direction * t_star, &value, &gradient,
                            with_color ? &color : nullptr, &cache.blocks)) {
          break;
        }
        if (value > 0.0f) {
          t_a = t_star;
          f_a = value;
        } else {
          t_b = t_star;
          f_b = value;
        }
        if (f_a > f_b) t_star = t_a + (t_b - t_a) * f_a / (f_a - f_b);
        t_hit = t_star;
        hit = true;
        break;
      }
      previous_valid = any_valid = true;
      previous_t = t;
      t += std::max(fine_step, 0.8f * f * truncation * inv_ray_length);
    }
    if (!hit) return false;
    const float gradient_norm = gradient.norm();
    if (!(gradient_norm > 1e-6f)) return false;
    const Eigen::Vector3f normal = camera_R_world * (gradient / gradient_norm);
    const Eigen::Vector3f vertex = ray_in_camera * t_hit;
    result.vertex_map.ptr<cv::Vec3f>(v)[u] = cv::Vec3f(vertex.x(), vertex.y(), vertex.z());
    result.normal_map.ptr<cv::Vec3f>(v)[u] = cv::Vec3f(normal.x(), normal.y(), normal.z());
    if (with_color) {
      result.color_map.ptr<cv::Vec3b>(v)[u] = cv::Vec3b(cv::saturate_cast<uint8_t>(color.x()),
                                                        cv::saturate_cast<uint8_t>(color.y()),
                                                        cv::saturate_cast<uint8_t>(color.z()));
    }
    hit_depth[static_cast<size_t>(v) * width + u] = t_hit;
    return true;
  };

  const int levels = std::clamp(impl.options.raycast_coarse_levels, 0, 6);
  for (int level = levels; level >= 0; --level) {
    const int s = 1 << level;       // this level's pixel spacing
    const int coarse = 2 * s;       // the previous level's spacing
    const int rows = (height + s - 1) / s;
    internal::ParallelFor(rows, impl.threads, std::max(1, 16 / s), [&](int begin, int end, int) {
      ProbeCache cache;
      for (int row = begin; row < end; ++row) {
        const int v = row * s;
        // Pixels of the coarser grid were cast at the previous level.
        const bool coarse_row = level < levels && v % coarse == 0;
        const int u_first = coarse_row ? s : 0, u_step = coarse_row ? coarse : s;
        for (int u = u_first; u < width; u += u_step) {
          const int tile = (v / kTile) * tiles_x + u / kTile;
          const float t_tile = std::max(tile_near[tile], depth_min);
          const float t_end = std::min(tile_far[tile], far_limit);
          if (!(t_tile < t_end)) continue;
          float t_start = t_tile;
          if (level < levels) {
            const int u0 = u / coarse * coarse, v0 = v / coarse * coarse;
            const int us[2] = {u0, u0 + coarse}, vs[2] = {v0, v0 + coarse};
            float nearest = std::numeric_limits<float>::infinity();
            bool all_hit = true;
            for (int j = 0; j < 2 && all_hit; ++j) {
              if (vs[j] >= height) continue;
              for (int i = 0; i < 2; ++i) {
                if (us[i] >= width) continue;
                const float d = hit_depth[static_cast<size_t>(vs[j]) * width + us[i]];
                if (!(d == d)) {
                  all_hit = false;
                  break;
                }
                nearest = std::min(nearest, d);
              }
            }
            if (all_hit) t_start = std::max(t_tile, nearest - hint_margin);
          }
          bool started_behind = false;
          if (!cast(cache, u, v, t_start, t_end, &started_behind) && started_behind &&
              t_start > t_tile) {
            cast(cache, u, v, t_tile, t_end, &started_behind);
          }
        }
      }
    });
  }
  return result;
}

size_t TsdfVolume::num_blocks() const { return impl_->blocks.size(); }

size_t TsdfVolume::memory_bytes() const {
  return (impl_->blocks.size() + impl_->spare.size()) * (sizeof(TsdfBlock) + sizeof(void*)) +
         impl_->index.memory_bytes() + impl_->touched.memory_bytes() + impl_->regions.memory_bytes();
}

void TsdfVolume::ForEachBlock(const std::function<void(const TsdfBlock&)>& visit) const {
  for (const auto& block : impl_->blocks) visit(*block);
}

const TsdfVoxel* TsdfVolume::FindVoxel(const Eigen::Vector3i& voxel_index) const {
  return impl_->Voxel(voxel_index.x(), voxel_index.y(), voxel_index.z());
}

const TsdfBlock* TsdfVolume::FindBlock(const Eigen::Vector3i& block_index) const {
  return impl_->Block(block_index.x(), block_index.y(), block_index.z());
}

Eigen::Vector3d TsdfVolume::VoxelCenter(const Eigen::Vector3i& voxel_index) const {
  return voxel_index.cast<double>() * impl_->options.voxel_size;
}

Eigen::Vector3i TsdfVolume::VoxelIndexOf(const Eigen::Vector3d& point_in_world) const {
  const Eigen::Vector3d scaled = point_in_world / impl_->options.voxel_size;
  return Eigen::Vector3i(static_cast<int>(std::floor(scaled.x() + 0.5)),
                         static_cast<int>(std::floor(scaled.y() + 0.5)),
                         static_cast<int>(std::floor(scaled.z() + 0.5)));
}

bool TsdfVolume::InterpolateTsdf(const Eigen::Vector3d& point_in_world, float* tsdf) const {
  return impl_->Trilinear((point_in_world / impl_->options.voxel_size).cast<float>(), tsdf, nullptr,
                          nullptr);
}

TsdfBlock& TsdfVolume::AllocateBlock(const Eigen::Vector3i& block_index) {
  const int32_t slot = impl_->index.Find(internal::PackBlockKey(block_index));
  if (slot >= 0) return *impl_->blocks[slot];
  // Unknown content: treated as near a surface by the raycast.
  return impl_->Adopt(impl_->TakeFreshBlock(block_index), /*in_band=*/true);
}

int TsdfVolume::num_integrated_frames() const { return impl_->frames; }

}  // namespace rgbd
