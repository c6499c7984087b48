#!/usr/bin/python3
"""Open3D 0.16 baseline on the same frames as `rgbd reconstruct`: RGB-D odometry chained frame to
frame (hybrid term, Park et al. 2017, or point-to-plane ICP), ScalableTSDFVolume integration, marching
cubes. Writes trajectory.txt (TUM format), mesh.ply and stats.json into --out.

Run with Debian's interpreter (/usr/bin/python3), which has python3-open3d.
"""
import argparse
import json
import os
import resource
import time

import numpy as np
import open3d as o3d


def read_index(path):
    rows = []
    for line in open(path):
        if line.startswith("#") or not line.strip():
            continue
        t, name = line.split()[:2]
        rows.append((float(t), name))
    return rows


def associate(colors, depths, max_dt=0.02):
    """TUM associate.py: greedy unique pairs by increasing time difference."""
    candidates = sorted(
        (abs(c[0] - d[0]), i, j) for i, c in enumerate(colors) for j, d in enumerate(depths) if abs(c[0] - d[0]) < max_dt)
    used_c, used_d, pairs = set(), set(), []
    for _, i, j in candidates:
        if i in used_c or j in used_d:
            continue
        used_c.add(i)
        used_d.add(j)
        pairs.append((colors[i], depths[j]))
    return sorted(pairs)


def quaternion_from_matrix(r):
    w = np.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2.0
    x = np.sqrt(max(0.0, 1.0 + r[0, 0] - r[1, 1] - r[2, 2])) / 2.0
    y = np.sqrt(max(0.0, 1.0 - r[0, 0] + r[1, 1] - r[2, 2])) / 2.0
    z = np.sqrt(max(0.0, 1.0 - r[0, 0] - r[1, 1] + r[2, 2])) / 2.0
    x = np.copysign(x, r[2, 1] - r[1, 2])
    y = np.copysign(y, r[0, 2] - r[2, 0])
    z = np.copysign(z, r[1, 0] - r[0, 1])
    return x, y, z, w


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("dataset")
    parser.add_argument("--out", required=True)
    parser.add_argument("--max-frames", type=int, default=0)
    parser.add_argument("--every", type=int, default=1)
    parser.add_argument("--method", choices=["hybrid", "icp"], default="hybrid")
    parser.add_argument("--voxel", type=float, default=0.01)
    parser.add_argument("--depth-max", type=float, default=4.0)
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)

    pairs = associate(read_index(os.path.join(args.dataset, "rgb.txt")), read_index(os.path.join(args.dataset, "depth.txt")))
    pairs = pairs[::args.every]
    if args.max_frames:
        pairs = pairs[:args.max_frames]
    # Freiburg 1 intrinsics as published by the benchmark (Open3D's pinhole model has no distortion).
    intrinsic = o3d.camera.PinholeCameraIntrinsic(640, 480, 517.3, 516.5, 318.6, 255.3)
    option = o3d.pipelines.odometry.OdometryOption()
    option.depth_max = args.depth_max
    jacobian = (o3d.pipelines.odometry.RGBDOdometryJacobianFromHybridTerm() if args.method == "hybrid" else None)
    volume = o3d.pipelines.integration.ScalableTSDFVolume(
        voxel_length=args.voxel, sdf_trunc=4 * args.voxel, color_type=o3d.pipelines.integration.TSDFVolumeColorType.RGB8)

    start = time.time()
    seconds = {"odometry": 0.0, "fusion": 0.0, "decode": 0.0}
    world_from_camera = np.eye(4)
    trajectory = []
    previous = None
    previous_pcd = None
    for (tc, color_name), (_, depth_name) in pairs:
        t0 = time.time()
        color = o3d.io.read_image(os.path.join(args.dataset, color_name))
        depth = o3d.io.read_image(os.path.join(args.dataset, depth_name))
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            color, depth, depth_scale=5000.0, depth_trunc=args.depth_max, convert_rgb_to_intensity=args.method == "hybrid")
        seconds["decode"] += time.time() - t0
        t0 = time.time()
        if previous is not None:
            if args.method == "hybrid":
                ok, previous_from_current, _ = o3d.pipelines.odometry.compute_rgbd_odometry(
                    rgbd, previous, intrinsic, np.eye(4), jacobian, option)
                # compute_rgbd_odometry returns the transform taking source (current) to target (previous).
                if ok:
                    world_from_camera = world_from_camera @ previous_from_current
            else:
                pcd = o3d.geometry.PointCloud.create_from_rgbd_image(rgbd, intrinsic).voxel_down_sample(0.02)
                pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.05, max_nn=30))
                result = o3d.pipelines.registration.registration_icp(
                    pcd, previous_pcd, 0.05, np.eye(4), o3d.pipelines.registration.TransformationEstimationPointToPlane())
                world_from_camera = world_from_camera @ result.transformation
        if args.method == "icp":
            previous_pcd = o3d.geometry.PointCloud.create_from_rgbd_image(rgbd, intrinsic).voxel_down_sample(0.02)
            previous_pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.05, max_nn=30))
        seconds["odometry"] += time.time() - t0
        previous = rgbd
        trajectory.append((tc, world_from_camera.copy()))
        t0 = time.time()
        rgbd_colour = o3d.geometry.RGBDImage.create_from_color_and_depth(
            color, depth, depth_scale=5000.0, depth_trunc=args.depth_max, convert_rgb_to_intensity=False)
        volume.integrate(rgbd_colour, intrinsic, np.linalg.inv(world_from_camera))
        seconds["fusion"] += time.time() - t0
    t0 = time.time()
    mesh = volume.extract_triangle_mesh()
    seconds["meshing"] = time.time() - t0
    o3d.io.write_triangle_mesh(os.path.join(args.out, "mesh.ply"), mesh, write_ascii=False, compressed=False)
    with open(os.path.join(args.out, "trajectory.txt"), "w") as f:
        for t, pose in trajectory:
            x, y, z, w = quaternion_from_matrix(pose[:3, :3])
            f.write(f"{t:.6f} {pose[0,3]:.9f} {pose[1,3]:.9f} {pose[2,3]:.9f} {x:.9f} {y:.9f} {z:.9f} {w:.9f}\n")
    stats = {
        "frames": len(trajectory),
        "wall_seconds": time.time() - start,
        "stages": seconds,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "vertices": len(mesh.vertices),
        "triangles": len(mesh.triangles),
    }
    json.dump(stats, open(os.path.join(args.out, "stats.json"), "w"), indent=2)
    print(json.dumps(stats))


if __name__ == "__main__":
    main()
