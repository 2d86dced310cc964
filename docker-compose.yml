# helipad landing system: every service in its own container, one Zenoh router per machine.
#
#   docker compose up                          # one machine, simulated Bebop (profile local)
#   COMPOSE_PROFILES=air docker compose up     # on the drone: air router, bridge, tracker, ibvs
#   COMPOSE_PROFILES=ground docker compose up  # on the ground: ground router, detector, recorder,
#                                              # live view (Foxglove: ws://localhost:8765)
#
# Everything uses the host network: the bridge must reach the Bebop's Wi-Fi (TCP 44444, UDP
# for commands and RTP video) and the routers must reach each other across the link, so every
# service connects to the router on its own machine at tcp/127.0.0.1:7447. The split's link is
# the ground router's port 7448 (config/ground-router.json5), reached by the air router
# (config/air-router.json5) at $HELIPAD_GROUND_LINK. What crosses it is decided by the air
# router's access-control and downsampling rules, not by our code.
# Settings for every service come from config/helipad.yaml (mounted at /config).
# tests/integration/test_compose.py checks this file without a Docker engine.

name: helipad

x-helipad: &helipad
  image: helipad-landing:latest
  build:
    context: .
    dockerfile: docker/Dockerfile
  network_mode: host
  restart: on-failure
  volumes:
    - ./config:/config:ro
  environment:
    HELIPAD_SETTINGS: /config/helipad.yaml
    HELIPAD_VEHICLE: ${HELIPAD_VEHICLE:-bebop1}

x-zenoh-router: &zenoh-router
  image: eclipse/zenoh:1.10.2
  network_mode: host
  restart: on-failure
  volumes:
    - ./config:/config:ro

services:
  # ---- routers: exactly one per machine -------------------------------------------------
  router:
    <<: *zenoh-router
    profiles: [local]
    command: ["--listen", "tcp/127.0.0.1:7447", "--no-multicast-scouting"]

  air-router:
    <<: *zenoh-router
    profiles: [air]
    command:
      - "-c"
      - "/config/air-router.json5"
      - "--listen"
      - "tcp/127.0.0.1:7447"
      - "--connect"
      - "${HELIPAD_GROUND_LINK:-tcp/192.168.42.10:7448}"

  ground-router:
    <<: *zenoh-router
    profiles: [ground]
    command:
      - "-c"
      - "/config/ground-router.json5"
      - "--listen"
      - "tcp/127.0.0.1:7447"
      - "--listen"
      - "tcp/0.0.0.0:7448"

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
