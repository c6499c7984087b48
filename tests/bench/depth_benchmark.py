#!/usr/bin/python3
"""Whole-run benchmark of the depth side: `rgbd reconstruct --no-rgb` and Open3D 0.16 (hybrid RGB-D
odometry and point-to-plane ICP, chained frame to frame, ScalableTSDFVolume) on the same frames in one
command. Prints a Markdown table (ATE via `rgbd eval`, wall time, peak RSS, mesh vertices, Draco and
PLY bytes, ratios ours/Open3D) and writes a top-view plot of the trajectories against ground truth.

  /usr/bin/python3 tests/bench/depth_benchmark.py [--dataset D] [--out DIR] [--skip-open3d]
"""
import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
RGBD = os.environ.get("RGBD_BIN", os.path.join(ROOT, "build", "bin", "rgbd"))  # RGBD_BIN: another build


def run_timed(cmd):
    """Runs cmd under /usr/bin/time to get its peak RSS; returns (seconds, peak_rss_mb)."""
    start = time.time()
    out = subprocess.run(["/usr/bin/time", "-f", "%M"] + cmd, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"failed: {' '.join(cmd)}\n{out.stderr[-2000:]}")
    rss_kb = float(out.stderr.strip().splitlines()[-1])
    return time.time() - start, rss_kb / 1024.0


def evaluate(gt, est):
    out = subprocess.run([RGBD, "eval", "--gt", gt, "--est", est, "--json"], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def read_tum(path):
    rows = [l.split() for l in open(path) if l.strip() and not l.startswith("#")]
    return np.array([[float(v) for v in r[:4]] for r in rows])


def aligned_positions(gt, est):
    """Umeyama (no scale) of est positions onto gt, associated by nearest timestamp within 0.02 s."""
    pairs = []
    for row in est:
        j = np.argmin(np.abs(gt[:, 0] - row[0]))
        if abs(gt[j, 0] - row[0]) < 0.02:
            pairs.append((row[1:4], gt[j, 1:4]))
    a = np.array([p[0] for p in pairs]).T
    b = np.array([p[1] for p in pairs]).T
    ma, mb = a.mean(1, keepdims=True), b.mean(1, keepdims=True)
    u, _, vt = np.linalg.svd((b - mb) @ (a - ma).T)
    d = np.diag([1, 1, np.sign(np.linalg.det(u @ vt))])
    r = u @ d @ vt
    return (r @ (a - ma) + mb).T, b.T


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--dataset", default=os.path.join(ROOT, "..", "shared", "data", "tum", "rgbd_dataset_freiburg1_rpy"))
    parser.add_argument("--out", default=os.path.join(ROOT, "out", "depth_benchmark"))
    parser.add_argument("--skip-open3d", action="store_true")
    parser.add_argument("--plot", default=os.path.join(ROOT, "docs", "images", "depth_trajectories.png"))
    args = parser.parse_args()
    gt = os.path.join(args.dataset, "groundtruth.txt")
    os.makedirs(args.out, exist_ok=True)

    rows = []
    ours_dir = os.path.join(args.out, "ours")
    seconds, rss = run_timed([RGBD, "reconstruct", args.dataset, "--out", ours_dir, "--no-rgb", "--quiet"])
    report = json.load(open(os.path.join(ours_dir, "report.json")))
    rows.append({
        "name": "ours (rgbd reconstruct --no-rgb)", "dir": ours_dir, "eval": evaluate(gt, os.path.join(ours_dir, "trajectory.txt")),
        "seconds": seconds, "rss": rss, "vertices": report["mesh"]["vertices"],
        "drc": os.path.getsize(os.path.join(ours_dir, "mesh.drc")), "ply": os.path.getsize(os.path.join(ours_dir, "mesh.ply"))})
    if not args.skip_open3d:
        for method in ("icp", "hybrid"):
            o3d_dir = os.path.join(args.out, "open3d_" + method)
            seconds, rss = run_timed(["/usr/bin/python3", os.path.join(ROOT, "tests", "bench", "open3d_baseline.py"),
                                      args.dataset, "--out", o3d_dir, "--method", method])
            stats = json.load(open(os.path.join(o3d_dir, "stats.json")))
            rows.append({
                "name": f"Open3D 0.16 {method} odometry + ScalableTSDF", "dir": o3d_dir,
                "eval": evaluate(gt, os.path.join(o3d_dir, "trajectory.txt")), "seconds": seconds, "rss": rss,
                "vertices": stats["vertices"], "drc": None, "ply": os.path.getsize(os.path.join(o3d_dir, "mesh.ply"))})

    print("| run | ATE RMSE (m) | ATE median (m) | ATE max (m) | wall (s) | peak RSS (MB) | vertices | Draco bytes | PLY bytes |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        a = r["eval"]["ate"]
        print(f"| {r['name']} | {a['rmse']:.4f} | {a['median']:.4f} | {a['max']:.4f} | {r['seconds']:.1f} | {r['rss']:.0f} | "
              f"{r['vertices']} | {r['drc'] if r['drc'] else '-'} | {r['ply']} |")
    ours = rows[0]
    for r in rows[1:]:
        print(f"\nours / {r['name']}: ATE RMSE x{ours['eval']['ate']['rmse'] / r['eval']['ate']['rmse']:.2f}, "
              f"wall x{ours['seconds'] / r['seconds']:.3f} ({r['seconds'] / ours['seconds']:.1f}x faster), "
              f"peak RSS x{ours['rss'] / r['rss']:.2f}, vertices x{ours['vertices'] / max(1, r['vertices']):.2f}")
    print(f"\nours: mesh.drc is 1/{ours['ply'] / ours['drc']:.1f} of mesh.ply")

    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        truth = read_tum(gt)
        fig, ax = plt.subplots(figsize=(7, 6))
        first = True
        for r in rows:
            est, ref = aligned_positions(truth, read_tum(os.path.join(r["dir"], "trajectory.txt")))
            if first:
                ax.plot(ref[:, 0], ref[:, 1], "k-", lw=2, label="ground truth")
                first = False
            ax.plot(est[:, 0], est[:, 1], lw=1.2, label=f"{r['name']} (ATE {r['eval']['ate']['rmse'] * 100:.1f} cm)")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal")
        ax.set_title("TUM fr1/rpy, first 200 frames, top view (aligned)")
        ax.legend(fontsize=8)
        os.makedirs(os.path.dirname(args.plot), exist_ok=True)
        fig.savefig(args.plot, dpi=110, bbox_inches="tight")
        print(f"\nplot: {args.plot}")
    except ImportError:
        print("matplotlib missing: no plot")


if __name__ == "__main__":
    main()
