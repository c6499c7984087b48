#!/usr/bin/python3
"""Renders PLY meshes side by side into one PNG (docs/images/dense_*.png), for docs/dense.md.

  /usr/bin/python3 worker/dense/render_meshes.py OUT.png A.ply [B.ply ...] [--titles "a,b"]

Each mesh's vertices are splatted with their colours into a virtual pinhole camera placed behind
and above the scene's centroid looking at it (the same camera for every mesh, so the panels
compare), with a z-buffer; no OpenGL (open3d's offscreen renderer needs EGL, absent on CI hosts).
"""
import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import open3d as o3d


def splat(points, colours, eye, target, width=640, height=480, focal=420.0):
    forward = target - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.array([0.0, 0.0, 1.0]))
    if np.linalg.norm(right) < 1e-6:
        right = np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rel = points - eye
    x, y, z = rel @ right, rel @ down, rel @ forward
    keep = z > 0.1
    u = np.round(focal * x[keep] / z[keep] + width / 2).astype(int)
    v = np.round(focal * y[keep] / z[keep] + height / 2).astype(int)
    zk, ck = z[keep], colours[keep]
    inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
    u, v, zk, ck = u[inside], v[inside], zk[inside], ck[inside]
    order = np.argsort(-zk)  # far first, near overwrite
    image = np.full((height, width, 3), 1.0)
    for du in (0, 1):  # 2x2 splats, so the vertex spacing does not show as gaps
        for dv in (0, 1):
            image[np.minimum(v[order] + dv, height - 1), np.minimum(u[order] + du, width - 1)] = ck[order]
    return image


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("out")
    parser.add_argument("meshes", nargs="+")
    parser.add_argument("--titles", default="")
    parser.add_argument("--eye", default="", help="x,y,z of the virtual camera (default: from the first mesh)")
    parser.add_argument("--target", default="", help="x,y,z it looks at")
    args = parser.parse_args()
    clouds = []
    for path in args.meshes:
        mesh = o3d.io.read_triangle_mesh(path)
        points = np.asarray(mesh.vertices)
        colours = np.asarray(mesh.vertex_colors) if mesh.has_vertex_colors() else np.full_like(points, 0.5)
        clouds.append((points, colours))
    first = clouds[0][0]
    target = np.array([float(c) for c in args.target.split(",")]) if args.target else np.median(first, axis=0)
    if args.eye:
        eye = np.array([float(c) for c in args.eye.split(",")])
    else:
        spread = np.percentile(first, 95, axis=0) - np.percentile(first, 5, axis=0)
        eye = target + np.array([0.0, -1.2, 0.8]) * max(spread.max(), 1.0)
    titles = args.titles.split(",") if args.titles else args.meshes
    fig, axes = plt.subplots(1, len(clouds), figsize=(6.4 * len(clouds), 5.2))
    axes = np.atleast_1d(axes)
    for axis, (points, colours), title in zip(axes, clouds, titles):
        axis.imshow(splat(points, colours, eye, target))
        axis.set_title(f"{title} ({len(points)} vertices)")
        axis.axis("off")
    fig.tight_layout()
    fig.savefig(args.out, dpi=100)


if __name__ == "__main__":
    main()
