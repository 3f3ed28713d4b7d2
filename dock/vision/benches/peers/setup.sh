#!/bin/sh
# Installs the dense SIFT benchmark's peers: VLFeat (Debian libvlfeat-dev, for the C harness
# vlfeat_dsift.c that the bench compiles with `cc`) and OpenCV (opencv-python-headless in a venv
# under the workspace's target/, used by opencv_sift.py).
set -eu
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../../../.." && pwd)
venv="$root/target/dsift-peers"

if ! [ -f /usr/include/vl/dsift.h ]; then
    sudo_cmd=""
    [ "$(id -u)" -eq 0 ] || sudo_cmd="sudo"
    $sudo_cmd apt-get install -y libvlfeat-dev
fi

if ! [ -x "$venv/bin/python3" ]; then
    python3 -m venv "$venv"
fi
"$venv/bin/pip" install --quiet opencv-python-headless numpy
echo "peers ready: VLFeat headers in /usr/include/vl, OpenCV in $venv"
