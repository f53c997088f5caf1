#!/usr/bin/env bash
# The local base image for machines without a container registry: Debian bookworm (python3 3.11)
# made by debootstrap from Debian's packages and loaded by `docker import`. Users who can pull
# images build on python:3.11-slim instead (docker/Dockerfile's default BASE_IMAGE).
#   docker/base/build.sh [TAG]      (default biped-base:bookworm; nothing to do if it exists)
# Environment: DEBIAN_MIRROR (default http://deb.debian.org/debian). Needs root (debootstrap).
set -euo pipefail
tag=${1:-biped-base:bookworm}
mirror=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
if docker image inspect "$tag" >/dev/null 2>&1; then
    echo "base image $tag exists"
    exit 0
fi
if ! command -v debootstrap >/dev/null; then
    apt-get update -qq && apt-get install -y -qq --no-install-recommends debootstrap >/dev/null
fi
root=$(mktemp -d /tmp/biped-base.XXXXXX)
trap 'rm -rf "$root"' EXIT
# python3-venv: the image's own virtual environment; libgl1 + libx11-6: dartpy loads them at import
debootstrap --variant=minbase --include=python3,python3-venv,libgl1,libx11-6 bookworm "$root" "$mirror" >/dev/null
rm -rf "$root"/var/cache/apt/archives/*.deb "$root"/var/lib/apt/lists/* "$root"/usr/share/doc/* "$root"/usr/share/man/*
tar -C "$root" -c . | docker import --change 'CMD ["/bin/bash"]' --change 'ENV LANG=C.UTF-8' - "$tag" >/dev/null
echo "base image $tag built: $(docker image inspect -f '{{.Size}}' "$tag" | awk '{printf "%.0f MB", $1/1e6}')"
