#!/usr/bin/env bash
# Chooses the base images of greentwin's three Dockerfiles and prints them as the variables
# compose/services.yml passes as build arguments (GREENTWIN_PYTHON_BASE=…, one a line), ready
# to append to .env: `scripts/docker-bases.sh >> .env`.
#
# With a registry the official images are pulled and used unchanged. Without one (a host that
# reaches only Debian's archive, PyPI and npm), stand-ins are built from Debian packages:
# `debootstrap --variant=minbase` of bookworm, `docker import`, then compose/bases/*.Dockerfile.
# Built bases stay in the engine, so later runs reuse them.
#
#   GREENTWIN_DOCKER_BASES=auto (default) | official | local
# Needs: a running engine (DOCKER_HOST); for local bases root, debootstrap and Debian's archive.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
mode=${GREENTWIN_DOCKER_BASES:-auto}
debian_image=greentwin-base/debian:bookworm

# name official-image local-image local-dockerfile
bases=(
  "GREENTWIN_PYTHON_BASE python:3.11-slim greentwin-base/python:3.11 python"
  "GREENTWIN_MOSQUITTO_BASE eclipse-mosquitto:2.0.18 greentwin-base/mosquitto:2 mosquitto"
  "GREENTWIN_NODE_BASE node:20-slim greentwin-base/node:20 node"
)

log() { echo "docker-bases: $*" >&2; }

have_image() { docker image inspect "$1" >/dev/null 2>&1; }

# An official image is usable when it is here already or a pull succeeds (fails in ms without
# a registry; bounded in case a registry answers slowly).
official_available() {
  have_image "$1" || timeout 300 docker pull -q "$1" >/dev/null 2>&1
}

# The first http(s) Debian mirror the host's apt uses, so the rootfs comes from the same place.
host_mirror() {
  local uri
  uri=$(grep -h -E '^(URIs:|deb )' /etc/apt/sources.list.d/*.sources /etc/apt/sources.list \
    2>/dev/null | grep -o -E 'https?://[^ ]+/debian/?( |$)' | head -n 1 | tr -d ' ' || true)
  echo "${uri:-http://deb.debian.org/debian}"
}

# Debian bookworm minbase, with the host's CA bundle (apt, pip and npm in later builds need it;
# copying it is seconds where installing ca-certificates is minutes).
build_debian() {
  have_image "$debian_image" && return 0
  command -v debootstrap >/dev/null || { log "debootstrap not installed (apt-get install debootstrap)"; exit 2; }
  local dir
  dir=$(mktemp -d /var/tmp/greentwin-rootfs.XXXXXX)
  log "debootstrap bookworm minbase from $(host_mirror) (a few minutes)"
  timeout 900 debootstrap --variant=minbase bookworm "$dir" "$(host_mirror)" >"$dir.log" 2>&1 \
    || { tail -n 20 "$dir.log" >&2; log "debootstrap failed"; rm -rf "$dir" "$dir.log"; exit 1; }
  # A second copy where update-ca-certificates finds it: a package that pulls in
  # ca-certificates (nodejs does) rebuilds the bundle, and the host's CAs must stay in it.
  mkdir -p "$dir/etc/ssl/certs" "$dir/usr/local/share/ca-certificates"
  cp /etc/ssl/certs/ca-certificates.crt "$dir/etc/ssl/certs/ca-certificates.crt"
  cp /etc/ssl/certs/ca-certificates.crt "$dir/usr/local/share/ca-certificates/host-bundle.crt"
  # Images are small and rebuilt whole: no apt caches, no docs.
  rm -rf "$dir"/var/cache/apt/archives/*.deb "$dir"/var/lib/apt/lists/*
  tar -C "$dir" -c . | docker import -c 'CMD ["bash"]' - "$debian_image" >/dev/null
  rm -rf "$dir" "$dir.log"
  log "imported $debian_image"
}

build_local() {
  local image=$1 file=$2
  log "building $image from compose/bases/$file.Dockerfile"
  local out
  out=$(mktemp)
  timeout 900 docker build --network host --build-arg "DEBIAN_BASE=$debian_image" -t "$image" \
    -f "$root/compose/bases/$file.Dockerfile" "$root/compose/bases" >"$out" 2>&1 \
    || { tail -n 30 "$out" >&2; rm -f "$out"; log "building $image failed"; exit 1; }
  rm -f "$out"
}

main() {
  local entry name official local_image file
  for entry in "${bases[@]}"; do
    read -r name official local_image file <<<"$entry"
    if [ "$mode" != local ] && official_available "$official"; then
      echo "$name=$official"
      continue
    fi
    [ "$mode" = official ] && { log "cannot pull $official (GREENTWIN_DOCKER_BASES=official)"; exit 1; }
    build_debian
    build_local "$local_image" "$file"
    echo "$name=$local_image"
  done
}

main "$@"
