"""Test support shared by the Python client test and the viewer's browser test: the TUM sample's
location and an `rgbd-server` started on 127.0.0.1 with free ports and one local worker."""
import os
import re
import subprocess
import threading


def tum_dir(root):
    """The TUM fr1/rpy sample beside the checkout (../shared/data), or None."""
    for base in ("../shared/data", os.path.join(root, "..", "shared", "data")):
        path = os.path.join(base, "tum", "rgbd_dataset_freiburg1_rpy")
        if os.path.isdir(path):
            return os.path.abspath(path)
    return None


def start_server(bin_dir, data_dir, token_name):
    """Creates a client token, starts rgbd-server on free loopback ports with one worker, and returns
    (process, log_file, token, grpc_address, http_address). The caller kills the process."""
    server_bin = os.path.join(bin_dir, "rgbd-server")
    token = subprocess.run([server_bin, "token", "create", "--data", data_dir, "--name", token_name,
                            "--role", "client"], check=True, capture_output=True, text=True).stdout.strip()
    # The server prints its addresses on stdout and logs to stderr.
    log = open(os.path.join(data_dir, "server.log"), "w")
    process = subprocess.Popen([server_bin, "--data", data_dir, "--listen", "127.0.0.1:0", "--http",
                                "127.0.0.1:0", "--workers", "1"], stdout=subprocess.PIPE, stderr=log, text=True)
    for line in process.stdout:
        match = re.search(r"listening grpc=(\S+) http=(\S+)", line)
        if match:
            # Keep draining stdout so that the server never blocks on a full pipe.
            threading.Thread(target=lambda: [None for _ in process.stdout], daemon=True).start()
            return process, log, token, match.group(1), match.group(2)
    process.kill()
    process.wait()
    raise RuntimeError("rgbd-server did not start (see %s)" % os.path.join(data_dir, "server.log"))
