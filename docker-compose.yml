# helipad landing system: every service in its own container, one Zenoh router per machine.
#
#   docker compose up                          # one machine, simulated Bebop (profile local)
#   COMPOSE_PROFILES=air docker compose up     # on the drone: air router, bridge, tracker, ibvs
#   COMPOSE_PROFILES=ground docker compose up  # on the ground: ground router, detector, recorder,
#                                              # live view (Foxglove: ws://localhost:8765)
#
# One image (docker/Dockerfile) runs everything, the routers included: a router is
# `python -m services.router`, a zenoh-python session in router mode, so it runs the same
# Zenoh (eclipse-zenoh, pinned in constraints.txt) as the services and applies the same
# config files (config/*-router.json5: access control, downsampling) as `helipad up` and the
# tests. Its base image is the build argument BASE_IMAGE (HELIPAD_BASE_IMAGE here; default
# python:3.11-slim). Without Docker Hub: HELIPAD_BASE_IMAGE=$(docker/dev-engine.sh | tail -1).
#
# Everything uses the host network: the bridge must reach the Bebop's Wi-Fi (TCP 44444, UDP
# for commands and RTP video) and the routers must reach each other across the link, so every
# service connects to the router on its own machine at tcp/127.0.0.1:7447 (plain TCP: each
# machine is one trust zone). The split's link is the ground router's port 7448 in mutual
# TLS (config/ground-router.json5), reached by the air router (config/air-router.json5) at
# $HELIPAD_GROUND_LINK; both routers mount $HELIPAD_CERTS (default ./certs) read-only at
# /etc/helipad/certs: ca.pem plus air.pem/air.key on the drone, ground.pem/ground.key on the
# ground station (README "Certificates for a drone and a ground station"). What crosses the
# link is decided by the routers' default-deny access control by certificate role and the
# air router's downsampling, not by our code. The `local` profile needs no certificates.
# Settings for every service come from config/helipad.yaml (mounted at /config).
# tests/integration/test_compose.py checks this file without a Docker engine;
# tests/integration/test_compose_up.py runs it (`docker compose up`, local and split).

name: helipad

x-common: &common
  image: helipad-landing:latest
  network_mode: host
  restart: on-failure
  volumes:
    - ./config:/config:ro
  environment:
    HELIPAD_SETTINGS: /config/helipad.yaml
    HELIPAD_VEHICLE: ${HELIPAD_VEHICLE:-bebop1}

# The routers build the image (one per profile: compose builds once per service that has
# `build`), always on `up` (seconds once cached): what runs is the checkout's code.
x-zenoh-router: &zenoh-router
  <<: *common
  pull_policy: build
  build:
    context: .
    dockerfile: docker/Dockerfile
    args:
      BASE_IMAGE: ${HELIPAD_BASE_IMAGE:-python:3.11-slim}
  # Healthy once something listens on 127.0.0.1:7447 (hex 1D17, state 0A = LISTEN): read
  # from the kernel's table, so the check never opens a connection to the router.
  healthcheck:
    test: ["CMD", "grep", "-q", ":1D17 00000000:0000 0A", "/proc/net/tcp"]
    interval: 2s
    timeout: 2s
    retries: 30

x-helipad: &helipad
  <<: *common
  pull_policy: never
  # Start once the router of this machine listens (a client that finds none exits, and
  # would only be restarted). Each profile has one of the three routers.
  depends_on:
    router: {condition: service_healthy, required: false}
    air-router: {condition: service_healthy, required: false}
    ground-router: {condition: service_healthy, required: false}

services:
  # ---- routers: exactly one per machine -------------------------------------------------
  router:
    <<: *zenoh-router
    profiles: [local]
    command:
      [python, -m, services.router, --listen, "tcp/127.0.0.1:7447", --no-multicast-scouting]

  # The split's routers, as `helipad up --split` starts them (services/launch.py): the link
  # in mutual TLS with this machine's certificate. The keys must be readable by the image's
  # user (uid 1000). A missing certificate is a one-line error ("--cert: no file ...").
  # Not --log-refusals: Zenoh then traces every access-control decision, several lines per
  # frame; add it to a command to see who was refused what (`docker compose logs`).
  air-router:
    <<: *zenoh-router
    profiles: [air]
    volumes: &router-certs
      - ./config:/config:ro
      - ${HELIPAD_CERTS:-./certs}:/etc/helipad/certs:ro
    command:
      - python
      - -m
      - services.router
      - --config
      - /config/air-router.json5
      - --listen
      - "tcp/127.0.0.1:7447"
      # The ground station's certificate must name this host (`certs issue ... --host`).
      - --connect
      - "${HELIPAD_GROUND_LINK:-tls/192.168.42.10:7448}"
      - --cert
      - /etc/helipad/certs/air.pem
      - --key
      - /etc/helipad/certs/air.key
      - --ca
      - /etc/helipad/certs/ca.pem

  ground-router:
    <<: *zenoh-router
    profiles: [ground]
    volumes: *router-certs
    command:
      - python
      - -m
      - services.router
      - --config
      - /config/ground-router.json5
      # The ground station's own services (detector, recorder, viz): the `ground` role.
      - --listen
      - "tcp/127.0.0.1:7447"
      # The link: drones (`air`), operators' `helipad cmd` (`operator`), viewers.
      - --listen
      - "tls/0.0.0.0:7448"
      - --cert
      - /etc/helipad/certs/ground.pem
      - --key
      - /etc/helipad/certs/ground.key
      - --ca
      - /etc/helipad/certs/ca.pem

  # ---- on board (air) ---------------------------------------------------------------------
  bebop_bridge:
    <<: *helipad
    profiles: [local, air]
    command:
      [python, -m, services.bebop_bridge, --mode, client, --connect, "tcp/127.0.0.1:7447",
       --no-multicast-scouting]

  tracker:
    <<: *helipad
    profiles: [local, air]
    command:
      [python, -m, services.tracker, --mode, client, --connect, "tcp/127.0.0.1:7447",
       --no-multicast-scouting]

  ibvs:
    <<: *helipad
    profiles: [local, air]
    command:
      [python, -m, services.ibvs, --mode, client, --connect, "tcp/127.0.0.1:7447",
       --no-multicast-scouting]

  # ---- ground (or on board when it can afford it) ---------------------------------------
  detector:
    <<: *helipad
    profiles: [local, ground]
    command:
      [python, -m, services.detector, --mode, client, --connect, "tcp/127.0.0.1:7447",
       --no-multicast-scouting]

  recorder:
    <<: *helipad
    profiles: [local, ground]
    volumes:
      - ./config:/config:ro
      - ./data:/data
    command:
      [python, -m, services.recorder, --mode, client, --connect, "tcp/127.0.0.1:7447",
       --no-multicast-scouting, --output, /data/run.mcap]

  # The live view: the recorder's Foxglove channels over WebSocket (foxglove-sdk). In
  # Foxglove, "Open connection", ws://localhost:8765 (set --host 0.0.0.0 to serve other
  # machines of the ground network).
  viz:
    <<: *helipad
    profiles: [local, ground]
    command:
      [python, -m, services.viz, --mode, client, --connect, "tcp/127.0.0.1:7447",
       --no-multicast-scouting, --port, "8765"]
