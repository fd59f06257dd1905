#!/usr/bin/env bash
# The service set live on a ROS 2 graph (DDS) against a Cyclone DDS peer, at 30 Hz for 60 s:
# the DDS hop of a 640 x 480 16UC1 image (the peer's send to the frame in shared memory), image
# stamp to /armpose/joint_states at the peer beside the shared-memory path's capture to pose, and
# the images lost on loopback. Writes benches/results/dds.json (benches/README.md, "Live on a
# ROS 2 graph (DDS)"; `python3 benches/tables.py` then writes its table).
#
#   bash benches/dds.sh                     # 300 images played 6 times at 30 Hz
#   bash benches/dds.sh --passes 2 --out /tmp/dds.json    # a shorter look; options: benches/dds.py
#
# It runs in a network namespace of its own (`unshare -n`: loopback only, and the peer talks
# unicast only), so nothing it sends leaves the machine; `unshare -n` needs root. It
# waits until the 1-minute load average is below 1.5 before it measures (--max-load). Needs
# pip install iceoryx2==0.10.0 cyclonedds==11.0.1 mcap==1.6.0 mcap-ros2-support==0.6.0.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --workspace --bins
exec unshare -n sh -c 'ip link set lo up && exec python3 benches/dds.py "$@"' dds.py "$@"
