#!/usr/bin/python3
"""TUM absolute trajectory error: associate by timestamp (<= 0.02 s), one rigid alignment
(Umeyama / Horn, no scale), RMSE of the position residuals. Stand-in for `rgbd eval` while
it does not exist.  Usage: eval_ate.py GROUNDTRUTH ESTIMATE"""
import sys
import numpy as np


def read(path):
    rows = []
    for line in open(path):
        line = line.strip()
        if not line or line.startswith('#'):
            continue
        rows.append([float(x) for x in line.split()[:8]])
    return np.array(rows)


def main():
    gt, est = read(sys.argv[1]), read(sys.argv[2])
    pairs = []
    for row in est:
        i = np.argmin(np.abs(gt[:, 0] - row[0]))
        if abs(gt[i, 0] - row[0]) <= 0.02:
            pairs.append((gt[i, 1:4], row[1:4]))
    truth = np.array([p[0] for p in pairs])
    estimate = np.array([p[1] for p in pairs])
    mu_t, mu_e = truth.mean(0), estimate.mean(0)
    cov = (truth - mu_t).T @ (estimate - mu_e)
    u, _, vt = np.linalg.svd(cov)
    s = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        s[2, 2] = -1
    rotation = u @ s @ vt
    aligned = (rotation @ (estimate - mu_e).T).T + mu_t
    err = np.linalg.norm(aligned - truth, axis=1)
    print('{"pairs": %d, "ate": {"rmse": %.4f, "mean": %.4f, "median": %.4f, "max": %.4f}}' %
          (len(err), np.sqrt((err ** 2).mean()), err.mean(), np.median(err), err.max()))


if __name__ == '__main__':
    main()
