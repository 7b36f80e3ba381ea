#!/usr/bin/env bash
# What the compose swarm's test (tests/docker/) needs on a fresh machine, installed by CI:
# Debian's Docker engine, docker-compose 1.29, Compose v2 and debootstrap, and the local
# base image (deploy/base_image.sh; cached by name, so a machine that has it skips the minute
# it takes).
# The test starts dockerd itself when none runs; this script stops the one it started.
set -euo pipefail
cd "$(dirname "$0")/.."
need=()
command -v dockerd >/dev/null || need+=(docker.io)
command -v docker-compose >/dev/null || need+=(docker-compose)
command -v debootstrap >/dev/null || need+=(debootstrap)
if ((${#need[@]})); then
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >/dev/null
fi
if ! docker compose version >/dev/null 2>&1; then
  # Compose v2 (the `docker compose` plugin) is not in bookworm; Debian trixie packages it
  # as docker-compose 2.x, a static binary that runs here. Fetched with a private apt state,
  # so the machine's own package sources stay as they are.
  state=$(mktemp -d)
  mkdir -p "$state/lists/partial" "$state/cache/archives/partial"
  echo "deb [signed-by=/usr/share/keyrings/debian-archive-keyring.gpg] http://deb.debian.org/debian trixie main" >"$state/sources.list"
  apt_private=(-o "Dir::Etc::sourcelist=$state/sources.list" -o Dir::Etc::sourceparts=-
    -o "Dir::State::Lists=$state/lists" -o "Dir::Cache=$state/cache")
  apt-get "${apt_private[@]}" update -qq
  (cd "$state" && apt-get "${apt_private[@]}" download docker-compose 2>/dev/null)
  dpkg-deb -x "$state"/docker-compose_2*.deb "$state/x"
  install -D -m 755 "$state/x/usr/libexec/docker/cli-plugins/docker-compose" \
    /usr/libexec/docker/cli-plugins/docker-compose
  rm -rf "$state"
  docker compose version >/dev/null
fi
started=""
if ! docker info >/dev/null 2>&1; then
  # No NAT or forwarding rules: the swarm's network is a private bridge, nothing published.
  dockerd --iptables=false >/tmp/ci-dockerd.log 2>&1 &
  started=$!
  for _ in $(seq 120); do docker info >/dev/null 2>&1 && break; sleep 0.5; done
fi
trap '[[ -n "$started" ]] && kill "$started" && wait "$started" || true' EXIT
docker info >/dev/null
deploy/base_image.sh >/dev/null
