#!/usr/bin/env bash
# A Docker engine, Compose v2 and a base image to build helipad's image, on a Debian machine.
#
#   docker/dev-engine.sh           # engine + compose + base image; prints the base image's name
#   docker/dev-engine.sh check     # exit 0 when an engine answers and `docker compose` is v2
#
# Every step is skipped when already done, so running it again costs a second:
#
# 1. The engine: Debian's docker.io (apt) when there is no dockerd.
# 2. Compose v2 (`docker compose`): an installed plugin, else the package of this Debian
#    release when it is v2, else Debian trixie's docker-compose (2.x) through a trixie
#    source pinned so that nothing else is ever taken from it (bookworm's own
#    docker-compose is 1.29, which rejects the compose file's top-level `name:`); the trixie
#    source is removed again once the package is in.
# 3. dockerd, started in the background (log /var/log/helipad-dockerd.log) when no engine
#    answers; waits for its socket.
# 4. The base image: $HELIPAD_BASE_IMAGE (default python:3.11-slim) when present or
#    pullable; else (Docker Hub out of reach) a local one, helipad-base:bookworm-N, made
#    with debootstrap: Debian bookworm minbase with python3 (3.11), a venv first on PATH
#    (so `pip` and `python` work as in python:3.11-slim), this machine's CA bundle and its
#    pip index settings (http(s) ones only), so pip inside the build reaches the same
#    package index this machine does. Built once; kept in the engine's image store.
#
# The last line on stdout is the base image to build with:
#   docker compose build --build-arg BASE_IMAGE="$(docker/dev-engine.sh | tail -1)"
# Installing and starting need root (apt, dockerd). Progress goes to stderr.
set -euo pipefail

OFFICIAL_BASE="${HELIPAD_BASE_IMAGE:-python:3.11-slim}"
# Bump when the recipe below changes: a new tag is built, the old one stays until pruned.
LOCAL_BASE="helipad-base:bookworm-1"
DOCKERD_LOG=/var/log/helipad-dockerd.log
TRIXIE_SOURCES=/etc/apt/sources.list.d/helipad-trixie.sources
TRIXIE_PIN=/etc/apt/preferences.d/helipad-trixie

say() { echo "dev-engine: $*" >&2; }
die() { echo "dev-engine: error: $*" >&2; exit 1; }

need_root() {
  [ "$(id -u)" = 0 ] || die "$1 needs root (run it with sudo)"
}

compose_is_v2() {
  local v
  v=$(docker compose version --short 2>/dev/null) || return 1
  [[ "${v#v}" =~ ^[2-9]\. ]]
}

engine_answers() { docker info >/dev/null 2>&1; }

apt_candidate() {  # the version apt would install, or empty
  apt-cache policy "$1" 2>/dev/null | awk '/Candidate:/ {print ($2 == "(none)") ? "" : $2}'
}

install_engine() {
  if command -v dockerd >/dev/null 2>&1; then return; fi
  need_root "installing docker.io"
  command -v apt-get >/dev/null || die "no dockerd and no apt-get: install a Docker engine"
  say "installing docker.io (Debian)"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
    docker.io iptables >/dev/null
}

link_compose_plugin() {  # a docker-compose 2.x binary found, but not as a CLI plugin
  local bin dir=/usr/local/lib/docker/cli-plugins
  bin=$(command -v docker-compose 2>/dev/null) || return 1
  "$bin" version --short 2>/dev/null | grep -Eq '^v?[2-9]\.' || return 1
  mkdir -p "$dir" && ln -sf "$bin" "$dir/docker-compose"
}

drop_trixie_source() {  # with its index: nothing else may ever come from it
  if [ -e "$TRIXIE_SOURCES" ] || [ -e "$TRIXIE_PIN" ]; then
    need_root "removing $TRIXIE_SOURCES"
    rm -f "$TRIXIE_SOURCES" "$TRIXIE_PIN"
    apt-get update -qq
  fi
}

install_compose() {
  drop_trixie_source  # left by an interrupted run
  if compose_is_v2; then return; fi
  if link_compose_plugin && compose_is_v2; then return; fi
  need_root "installing compose v2"
  command -v apt-get >/dev/null || die "no compose v2 and no apt-get: install docker compose v2"
  apt-get update -qq
  local pkg
  for pkg in docker-compose-plugin docker-compose-v2; do
    if [ -n "$(apt_candidate "$pkg")" ]; then
      say "installing $pkg (Debian)"
      DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$pkg" >/dev/null
      compose_is_v2 && return
    fi
  done
  if [[ "$(apt_candidate docker-compose)" =~ ^2\. ]]; then
    say "installing docker-compose $(apt_candidate docker-compose) (Debian)"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq docker-compose >/dev/null
  else
    say "this release's docker-compose is $(apt_candidate docker-compose); taking trixie's (2.x)"
    cat >"$TRIXIE_SOURCES" <<'EOF'
# Added by helipad's docker/dev-engine.sh for one package: docker-compose 2.x.
Types: deb
URIs: http://deb.debian.org/debian
Suites: trixie
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
EOF
    # Never chosen automatically: only what is asked for as pkg/trixie comes from trixie.
    printf 'Package: *\nPin: release n=trixie\nPin-Priority: -10\n\n%s\n%s\n%s\n' \
      'Package: docker-compose' 'Pin: release n=trixie' 'Pin-Priority: 500' >"$TRIXIE_PIN"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
      docker-compose/trixie >/dev/null || true
    drop_trixie_source
  fi
  link_compose_plugin || true
  compose_is_v2 || die "docker compose is still not v2 ($(docker compose version 2>&1 | head -1))"
}

start_engine() {
  if engine_answers; then return; fi
  need_root "starting dockerd"
  if ! pgrep -x dockerd >/dev/null; then
    say "starting dockerd (log $DOCKERD_LOG)"
    # setsid: the engine outlives this script and the shell (or test) that ran it.
    setsid dockerd >>"$DOCKERD_LOG" 2>&1 </dev/null &
  fi
  local i
  for i in $(seq 1 120); do
    engine_answers && return
    sleep 0.5
  done
  tail -20 "$DOCKERD_LOG" >&2 || true
  die "dockerd did not answer within 60 s (log $DOCKERD_LOG)"
}

have_image() { docker image inspect "$1" >/dev/null 2>&1; }

pip_settings() {  # this machine's http(s) pip index settings, as pip.conf lines
  local py key word value
  py=$(command -v python3 || true)
  [ -n "$py" ] || return 0
  for key in index-url extra-index-url trusted-host; do
    value=""
    for word in $("$py" -m pip config list 2>/dev/null \
        | sed -n "s/^[a-z:]*\.$key='\(.*\)'$/\1/p"); do
      # file:// indexes are folders of this machine: not there inside the build.
      case "$key:$word" in
        trusted-host:*|*:http://*|*:https://*) value="$value $word" ;;
      esac
    done
    if [ -n "$value" ]; then echo "$key =$value"; fi
  done
}

build_local_base() {
  need_root "building the base image (debootstrap)"
  command -v debootstrap >/dev/null || {
    say "installing debootstrap (Debian)"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap >/dev/null
  }
  local root mirror
  root=$(mktemp -d /var/tmp/helipad-base.XXXXXX)
  BASE_ROOT=$root  # removed on exit, whatever happens
  trap 'rm -rf "$BASE_ROOT" "$BASE_ROOT.log"' EXIT
  mirror=http://deb.debian.org/debian
  say "building $LOCAL_BASE with debootstrap (bookworm minbase + python3; a few minutes, once)"
  debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates \
    bookworm "$root" "$mirror" >"$root.log" 2>&1 || { tail -20 "$root.log" >&2; die "debootstrap failed"; }
  # This machine's CA bundle (it may hold a proxy's CA that the index is reached through).
  if [ -f /etc/ssl/certs/ca-certificates.crt ]; then
    cp /etc/ssl/certs/ca-certificates.crt "$root/etc/ssl/certs/ca-certificates.crt"
  fi
  chroot "$root" python3 -m venv /opt/python
  { echo "[global]"; echo "cert = /etc/ssl/certs/ca-certificates.crt"; pip_settings; } \
    >"$root/etc/pip.conf"
  chroot "$root" /opt/python/bin/python -m pip --version >&2
  rm -rf "$root"/var/cache/apt/archives/*.deb "$root"/var/lib/apt/lists/*
  tar -C "$root" -c . | docker import \
    --change 'ENV PATH=/opt/python/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'ENV LANG=C.UTF-8' \
    --change 'ENV SSL_CERT_FILE=/etc/ssl/certs/ca-certificates.crt' \
    --change 'CMD ["python3"]' \
    - "$LOCAL_BASE" >/dev/null
  say "built $LOCAL_BASE"
}

base_image() {
  # The official image when it is here; else the local one made earlier (the registry
  # was out of reach then: not asked again); else a pull; else make the local one.
  if have_image "$OFFICIAL_BASE"; then echo "$OFFICIAL_BASE"; return; fi
  if have_image "$LOCAL_BASE"; then echo "$LOCAL_BASE"; return; fi
  if timeout 60 docker pull -q "$OFFICIAL_BASE" >/dev/null 2>&1; then
    echo "$OFFICIAL_BASE"; return
  fi
  say "$OFFICIAL_BASE cannot be pulled (no registry); making a local base image"
  build_local_base
  echo "$LOCAL_BASE"
}

case "${1:-all}" in
  check) engine_answers && compose_is_v2 ;;
  all)
    install_engine
    install_compose
    start_engine
    base_image
    ;;
  *) die "usage: $0 [all|check]" ;;
esac
