#!/usr/bin/python3
"""The viewer in a real browser (issue 12): `rgbd-server --workers 1` reconstructs 60 frames of
the TUM sample uploaded with the Python client, then Debian's headless Chromium, driven by
playwright-core (npm, pinned, installed into the build directory on first use), opens
/viewer/{job}#token=... and viewer_browser.mjs checks that the page gets ready, the canvas is not
blank, the depth-only toggle and the report work, and that the console shows no error.

Run by ctest (server/api/CMakeLists.txt) from the repository root with RGBD_BINARY_DIR set; the
screenshot goes to $RGBD_BINARY_DIR/viewer_screenshot.png (or $VIEWER_SCREENSHOT).
Environment: VIEWER_PIPELINE_OPTIONS (default '{"no_rgb": true}'), VIEWER_FRAMES (default 60).
"""
import json
import os
import shutil
import subprocess
import sys
import tempfile
import unittest

ROOT = os.environ.get("RGBD_SOURCE_DIR", os.getcwd())
BUILD = os.environ.get("RGBD_BINARY_DIR", os.path.join(ROOT, "build"))
BIN = os.path.join(BUILD, "bin")
HERE = os.path.dirname(os.path.abspath(__file__))
PLAYWRIGHT_VERSION = "1.65.2"
sys.path.insert(0, os.path.join(ROOT, "client", "python"))
import local_server  # noqa: E402
import rgbd_client  # noqa: E402


def tum_dir():
    return local_server.tum_dir(ROOT)


def ensure_playwright():
    prefix = os.path.join(BUILD, "_deps", "playwright-%s" % PLAYWRIGHT_VERSION)
    if not os.path.isdir(os.path.join(prefix, "node_modules", "playwright-core")):
        os.makedirs(prefix, exist_ok=True)
        subprocess.run(["npm", "install", "--no-save", "--no-package-lock", "--no-audit",
                        "--no-fund", "--prefix", prefix, "playwright-core@" + PLAYWRIGHT_VERSION],
                       check=True, timeout=600)
    return prefix


class ViewerBrowserTest(unittest.TestCase):
    def setUp(self):
        self.data = tempfile.mkdtemp(prefix="rgbd_viewer_browser_")
        self.server = None

    def tearDown(self):
        if self.server is not None:
            self.server.kill()
            self.server.wait()
        shutil.rmtree(self.data, ignore_errors=True)

    def start_server(self):
        self.server, self.log, token, grpc_address, http_address = local_server.start_server(
            BIN, self.data, "viewer")
        return token, grpc_address, http_address

    def test_viewer_shows_the_mesh_of_a_finished_job(self):
        dataset = tum_dir()
        self.assertIsNotNone(dataset, "the TUM sample is not under ../shared/data")
        self.assertTrue(os.access("/usr/bin/chromium", os.X_OK),
                        "Debian's chromium is not installed (deploy/install-deps.sh)")
        playwright = ensure_playwright()
        token, grpc_address, http_address = self.start_server()
        client = rgbd_client.Client(grpc_address, token, os.path.join(self.data, "stubs"))
        _, job_id, _ = client.upload(
            dataset, int(os.environ.get("VIEWER_FRAMES", "60")),
            os.environ.get("VIEWER_PIPELINE_OPTIONS", '{"no_rgb": true}'))
        job = client.wait(job_id, 900)
        self.assertEqual(job.state, client.pb2.JOB_STATE_SUCCEEDED, job.error)
        screenshot = os.environ.get("VIEWER_SCREENSHOT", os.path.join(BUILD, "viewer_screenshot.png"))
        url = "http://%s/viewer/%s#token=%s" % (http_address, job_id, token)
        run = subprocess.run(["node", os.path.join(HERE, "viewer_browser.mjs"), url, screenshot],
                             env=dict(os.environ, PLAYWRIGHT_DIR=playwright),
                             capture_output=True, text=True, timeout=600)
        lines = run.stdout.strip().splitlines()
        summary = json.loads(lines[-1]) if lines else {}
        self.assertEqual(run.returncode, 0, run.stdout + run.stderr)
        self.assertEqual(summary["errors"], [])
        self.assertGreater(summary["vertices"], 1000)
        self.assertGreater(summary["non_blank"], 0.02)
        print(json.dumps(summary))


if __name__ == "__main__":
    unittest.main()
