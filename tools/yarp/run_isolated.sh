#!/usr/bin/env bash
# Run a command in a private network namespace that has only loopback (127.0.0.1), so that the
# real YARP peer (yarpserver starts a multicast fallback on 224.2.1.1:10001) can never send a
# packet off this machine. Root uses `unshare --net`; others a user namespace.
set -euo pipefail
if [ "$(id -u)" = 0 ]; then
  exec unshare --net -- bash -c 'ip link set lo up && exec "$@"' bash "$@"
else
  exec unshare --user --map-root-user --net -- bash -c 'ip link set lo up && exec "$@"' bash "$@"
fi
