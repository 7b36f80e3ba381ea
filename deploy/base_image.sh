#!/usr/bin/env bash
# Makes the local base image of the swarm's container image from Debian's own packages, for
# machines where no container registry is reachable: a bookworm minbase root file system with
# Python 3.11 and venv, imported as one layer. Cached by name: a second run reuses the image.
#
#   deploy/base_image.sh                 # -> swarm-base:bookworm (built once)
#   deploy/base_image.sh NAME            # another name
#   FORCE=1 deploy/base_image.sh         # rebuild even if the image exists
#
# Needs root (debootstrap) and a running Docker engine. Prints the image name on stdout.
set -euo pipefail
NAME="${1:-swarm-base:bookworm}"
SUITE="${SUITE:-bookworm}"

if [[ "${FORCE:-0}" != 1 ]] && docker image inspect "$NAME" >/dev/null 2>&1; then
  echo "base_image: $NAME exists, reused" >&2
  echo "$NAME"
  exit 0
fi
command -v debootstrap >/dev/null || { echo "base_image: debootstrap missing (apt-get install debootstrap)" >&2; exit 1; }

ROOTFS="$(mktemp -d /tmp/swarm-base.XXXXXX)"
trap 'rm -rf "$ROOTFS"' EXIT
# python3-venv brings ensurepip, so the image can make its venv without any registry;
# passwd (useradd) and base-passwd (the dialout group) are in minbase already.
echo "base_image: debootstrap $SUITE into $ROOTFS" >&2
debootstrap --variant=minbase --include=python3,python3-venv "$SUITE" "$ROOTFS" >&2
# Keep the image small: package lists and caches are of no use inside a container.
rm -rf "$ROOTFS"/var/lib/apt/lists/* "$ROOTFS"/var/cache/apt/*.bin "$ROOTFS"/var/cache/apt/archives/*.deb
tar -C "$ROOTFS" --numeric-owner -c . | docker import \
  --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
  --change 'CMD ["python3"]' - "$NAME" >&2
echo "base_image: imported $NAME" >&2
echo "$NAME"
