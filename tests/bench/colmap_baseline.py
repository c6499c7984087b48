#!/usr/bin/python3
"""COLMAP 3.8 against our RGB front end + SfM on the same images, in the same run (issue #6).

Runs, one after the other on the same machine:
  1. ours: sfm_tool (SIFT, matching, Algorithm 1, key frames, SfM, Algorithms 2-3) on the dataset,
     which also lists the key frames' colour images (keyframe_images.txt);
  2. COLMAP 3.8 on exactly those key-frame images (or, with --all-frames, on every colour image):
     feature_extractor (CPU SIFT, one OPENCV camera with the dataset's calibration held fixed),
     sequential_matcher (CPU), mapper, model_analyzer, model_converter (TXT);
and evaluates every trajectory with our `rgbd eval` against the ground truth: the up-to-scale SfM
key-frame poses of both after a similarity alignment (`--scale`), and our metric trajectories
(trajectory_rgb.txt of eq. 19, the initial poses of the same key frames) after a rigid one.

Writes DIR/colmap_baseline.json and DIR/colmap_baseline.md (a Markdown table) and prints the table.

  /usr/bin/python3 tests/bench/colmap_baseline.py ../shared/data/tum/rgbd_dataset_freiburg1_rpy \
      --sfm-tool build-rgb/bench/sfm_tool --rgbd build-rgb/bin/rgbd --out /tmp/colmap_cmp \
      [--poses-depth TRAJECTORY.txt] [--all-frames] [--threads N]

Needs `colmap` (Debian 12: apt-get install --no-install-recommends colmap; deploy/install-deps.sh
--with-peers). The TUM layout's rgb/<timestamp>.png names give the COLMAP images' timestamps.
"""
import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time

import numpy as np


def run(cmd, log, env=None):
    """Runs cmd, appends its output to log, returns (wall seconds, stdout+stderr)."""
    start = time.monotonic()
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    seconds = time.monotonic() - start
    with open(log, "a") as f:
        f.write("$ " + " ".join(cmd) + "\n" + proc.stdout + "\n")
    if proc.returncode != 0:
        sys.exit(f"colmap_baseline: {' '.join(cmd[:2])} failed ({proc.returncode}), see {log}")
    return seconds, proc.stdout


def quat_to_matrix(qw, qx, qy, qz):
    n = np.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw, qx, qy, qz = qw / n, qx / n, qy / n, qz / n
    return np.array([
        [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
        [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
        [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)]])


def matrix_to_quat(r):
    """(qx, qy, qz, qw) of a rotation matrix."""
    w = np.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = np.sqrt(max(0.0, 1.0 + r[0, 0] - r[1, 1] - r[2, 2])) / 2
    y = np.sqrt(max(0.0, 1.0 - r[0, 0] + r[1, 1] - r[2, 2])) / 2
    z = np.sqrt(max(0.0, 1.0 - r[0, 0] - r[1, 1] + r[2, 2])) / 2
    x = np.copysign(x, r[2, 1] - r[1, 2])
    y = np.copysign(y, r[0, 2] - r[2, 0])
    z = np.copysign(z, r[1, 0] - r[0, 1])
    return x, y, z, w


def colmap_trajectory(images_txt, out_path):
    """COLMAP's images.txt (camera_from_world: QW QX QY QZ TX TY TZ) -> TUM world_from_camera."""
    rows = []
    with open(images_txt) as f:
        lines = [l for l in f if not l.startswith("#")]
    for header in lines[0::2]:
        parts = header.split()
        if len(parts) < 10:
            continue
        qw, qx, qy, qz, tx, ty, tz = map(float, parts[1:8])
        name = parts[9]
        stamp = float(re.sub(r"\.(png|jpg)$", "", os.path.basename(name)))
        r = quat_to_matrix(qw, qx, qy, qz)
        centre = -r.T @ np.array([tx, ty, tz])
        rows.append((stamp, centre, matrix_to_quat(r.T)))
    rows.sort(key=lambda row: row[0])
    with open(out_path, "w") as f:
        f.write("# timestamp tx ty tz qx qy qz qw (world_from_camera, COLMAP model frame)\n")
        for stamp, c, q in rows:
            f.write("%.6f %.9f %.9f %.9f %.9f %.9f %.9f %.9f\n" % (stamp, *c, *q))
    return len(rows)


def evaluate(rgbd, gt, est, scale):
    cmd = [rgbd, "eval", "--gt", gt, "--est", est, "--json"] + (["--scale"] if scale else [])
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if proc.returncode != 0:
        return {"error": proc.stderr.strip()}
    return json.loads(proc.stdout)


def calibration_params(dataset):
    """fx, fy, cx, cy, k1, k2, p1, p2 of COLMAP's OPENCV model (TUM Freiburg defaults by name)."""
    name = os.path.basename(os.path.normpath(dataset))
    table = {  # the TUM benchmark's published colour intrinsics
        "freiburg1": (517.3, 516.5, 318.6, 255.3, 0.2624, -0.9531, -0.0054, 0.0026),
        "freiburg2": (520.9, 521.0, 325.1, 249.7, 0.2312, -0.7849, -0.0033, -0.0001),
        "freiburg3": (535.4, 539.2, 320.1, 247.6, 0.0, 0.0, 0.0, 0.0),
    }
    for key, params in table.items():
        if key in name:
            return params
    sys.exit("colmap_baseline: no calibration known for " + name)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dataset")
    parser.add_argument("--out", required=True)
    parser.add_argument("--sfm-tool", default="build/bench/sfm_tool")
    parser.add_argument("--rgbd", default="build/bin/rgbd")
    parser.add_argument("--poses-depth", help="initial poses: a depth trajectory (the pipeline's trajectory.txt); "
                        "default: the ground truth")
    parser.add_argument("--all-frames", action="store_true", help="COLMAP on every colour image, not the key frames")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()

    out = os.path.abspath(args.out)
    if os.path.exists(out):
        shutil.rmtree(out)
    os.makedirs(out)
    log = os.path.join(out, "log.txt")
    gt = os.path.join(args.dataset, "groundtruth.txt")
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")

    # 1. Ours.
    ours_dir = os.path.join(out, "ours")
    os.makedirs(ours_dir)
    cmd = [args.sfm_tool, args.dataset, "--out", ours_dir]
    if args.poses_depth:
        cmd += ["--poses-depth", args.poses_depth]
    ours_seconds, ours_stdout = run(cmd, log)
    ours = json.loads(ours_stdout[ours_stdout.index("{"):])

    # 2. COLMAP on the same images.
    image_dir = os.path.join(out, "images")
    os.makedirs(image_dir)
    if args.all_frames:
        with open(os.path.join(args.dataset, "rgb.txt")) as f:
            images = [os.path.join(args.dataset, l.split()[1]) for l in f if l.strip() and not l.startswith("#")]
        images = images[:ours["frames"]]
    else:
        with open(os.path.join(ours_dir, "keyframe_images.txt")) as f:
            images = [l.strip() for l in f if l.strip()]
    for path in images:
        os.symlink(os.path.abspath(path), os.path.join(image_dir, os.path.basename(path)))
    database = os.path.join(out, "database.db")
    sparse = os.path.join(out, "sparse")
    os.makedirs(sparse)
    params = ",".join(str(v) for v in calibration_params(args.dataset))
    threads = str(args.threads)
    t_extract, _ = run(["colmap", "feature_extractor", "--database_path", database, "--image_path", image_dir,
                        "--ImageReader.camera_model", "OPENCV", "--ImageReader.single_camera", "1",
                        "--ImageReader.camera_params", params, "--SiftExtraction.use_gpu", "0",
                        "--SiftExtraction.num_threads", threads], log, env)
    t_match, _ = run(["colmap", "sequential_matcher", "--database_path", database, "--SiftMatching.use_gpu", "0",
                      "--SiftMatching.num_threads", threads], log, env)
    t_map, _ = run(["colmap", "mapper", "--database_path", database, "--image_path", image_dir, "--output_path",
                    sparse, "--Mapper.ba_refine_focal_length", "0", "--Mapper.ba_refine_principal_point", "0",
                    "--Mapper.ba_refine_extra_params", "0", "--Mapper.num_threads", threads], log, env)
    models = sorted(d for d in os.listdir(sparse) if os.path.isdir(os.path.join(sparse, d)))
    colmap = {"images": len(images), "models": len(models), "seconds_extract": t_extract, "seconds_match": t_match,
              "seconds_map": t_map, "seconds_total": t_extract + t_match + t_map}
    if models:
        # The largest model (most registered images).
        best, best_count = None, -1
        for m in models:
            _, text = run(["colmap", "model_analyzer", "--path", os.path.join(sparse, m)], log, env)
            registered = int(re.search(r"Registered images:\s*(\d+)", text).group(1))
            if registered > best_count:
                best, best_count, best_text = m, registered, text
        colmap["registered_images"] = best_count
        colmap["points"] = int(re.search(r"Points:\s*(\d+)", best_text).group(1))
        colmap["mean_reprojection_error_px"] = float(re.search(r"Mean reprojection error:\s*([0-9.]+)",
                                                               best_text).group(1))
        colmap["mean_track_length"] = float(re.search(r"Mean track length:\s*([0-9.]+)", best_text).group(1))
        text_dir = os.path.join(out, "colmap_txt")
        os.makedirs(text_dir)
        run(["colmap", "model_converter", "--input_path", os.path.join(sparse, best), "--output_path", text_dir,
             "--output_type", "TXT"], log, env)
        trajectory = os.path.join(out, "colmap_keyframes.txt")
        colmap_trajectory(os.path.join(text_dir, "images.txt"), trajectory)
        colmap["ate_similarity"] = evaluate(args.rgbd, gt, trajectory, True)
    else:
        colmap["registered_images"] = 0

    sfm = ours["sfm"]
    result = {
        "dataset": args.dataset,
        "initial_poses": args.poses_depth or "ground truth",
        "colmap_images": "all frames" if args.all_frames else "our key frames",
        "ours": {
            "key_frames": ours["keyframes"], "registered_images": sfm["registered_images"],
            "sfm_path": ours["sfm_path"], "points": sfm["points"],
            "mean_reprojection_error_px": sfm["reprojection_rmse_px"],  # RMSE (COLMAP prints a mean)
            "seconds_total": ours_seconds, "seconds_front_end": ours["front_end_seconds"],
            "seconds_sfm_and_registration": ours["seconds_sfm_and_registration"],
            "ate_similarity_sfm": evaluate(args.rgbd, gt, os.path.join(ours_dir, "sfm_keyframes.txt"), True),
            "ate_rigid_trajectory_rgb": evaluate(args.rgbd, gt, os.path.join(ours_dir, "trajectory_rgb.txt"), False),
            "ate_rigid_initial_keyframes": evaluate(args.rgbd, gt, os.path.join(ours_dir, "initial_keyframes.txt"),
                                                    False),
            "registration": ours.get("registration"),
        },
        "colmap": colmap,
    }
    with open(os.path.join(out, "colmap_baseline.json"), "w") as f:
        json.dump(result, f, indent=2)

    def ate(entry):
        return "%.2f cm (%d poses)" % (100 * entry["ate"]["rmse"], entry["pairs"]) if "ate" in entry else "n/a"

    o, c = result["ours"], colmap
    table = [
        "| | ours (front end + SfM) | COLMAP 3.8 (CPU SIFT, sequential, mapper) |",
        "|---|---|---|",
        "| images in | %d key frames (of %d frames) | %d (%s) |" % (o["key_frames"], ours["frames"], c["images"],
                                                              result["colmap_images"]),
        "| registered images | %d (%s SfM) | %d (largest of %d models) |" % (
            o["registered_images"], o["sfm_path"], c.get("registered_images", 0), c["models"]),
        "| sparse points | %d | %s |" % (o["points"], c.get("points", "n/a")),
        "| reprojection error | %.3f px (RMSE) | %s px (mean) |" % (
            o["mean_reprojection_error_px"], c.get("mean_reprojection_error_px", "n/a")),
        "| key-frame ATE after similarity alignment | %s | %s |" % (
            ate(o["ate_similarity_sfm"]), ate(c["ate_similarity"]) if "ate_similarity" in c else "n/a"),
        "| wall time | %.1f s (front end %.1f s, SfM + registration %.2f s) | %.1f s (extract %.1f, match %.1f, "
        "map %.1f) |" % (o["seconds_total"], o["seconds_front_end"], o["seconds_sfm_and_registration"],
                         c["seconds_total"], c["seconds_extract"], c["seconds_match"], c["seconds_map"]),
        "",
        "Our metric trajectories on the same key frames (rigid alignment, `rgbd eval`): eq. 19 "
        "trajectory_rgb.txt %s; the initial poses %s." % (ate(o["ate_rigid_trajectory_rgb"]),
                                                           ate(o["ate_rigid_initial_keyframes"])),
    ]
    with open(os.path.join(out, "colmap_baseline.md"), "w") as f:
        f.write("\n".join(table) + "\n")
    print("\n".join(table))


if __name__ == "__main__":
    main()
