"""A watcher run INSIDE a compose container: ``python - MODE TIMEOUT_S [SERVICE...] < this``.

tests/integration/test_compose_up.py pipes this file into ``docker compose exec -T <router>
python -``, so it runs in that router's network namespace, with the image's own code, and
connects where the services do (tcp/127.0.0.1:7447). It prints ``READY`` once every named
service's liveliness token is seen, then one JSON line when the drone has landed (or at
the timeout), and exits 0; 1 when the services never all came up.

* ``observe`` (a router with the bridge on it): the landing as ``helipad up`` summarises
  it: touchdown error from ``sim/truth``, flight time, the final ``bridge/status``
  (latency, frames).
* ``spy`` (the ground router of a split): how many messages of every key arrived on the
  ground side, until the drone's ``state`` says it has landed.
"""

from __future__ import annotations

import json
import sys
import time

from schemas import VehicleState, to_json_dict
from schemas.keys import KEYS
from services.launch import Observer, client_node, truth_errors, wait_alive

ENDPOINT = "tcp/127.0.0.1:7447"


def observe(node, timeout_s: float) -> dict:
    observer = Observer(node)
    deadline = time.monotonic() + timeout_s
    airborne_at_s = None
    while time.monotonic() < deadline and not observer.poll().landed:
        if airborne_at_s is None and observer.obs.airborne:
            airborne_at_s = node.now_s()  # the take-off comes from `helipad cmd takeoff`
        time.sleep(0.05)
    obs = observer.obs
    # The bridge publishes bridge/status on the touchdown: the final figures.
    status = observer.wait_status(lambda s: s.flying_state == "landed", 3.0)
    status = status or observer.last_status
    pos_err, yaw_err = truth_errors(obs.truth)
    flight_s = None
    if airborne_at_s is not None and obs.landed_at_s is not None:
        flight_s = round(obs.landed_at_s - airborne_at_s, 2)
    return {
        "landed": obs.landed,
        "airborne": obs.airborne,
        "last_state": obs.last_state,
        "pos_err_m": pos_err,
        "yaw_err_deg": yaw_err,
        "time_s": flight_s,
        "tracks": len(obs.track_seqs),
        "bridge_status": None if status is None else to_json_dict(status),
    }


def spy(node, timeout_s: float) -> dict:
    subs = {k.name: node.subscribe_raw(f"helipad/*/{k.name}", depth=64, label=k.name) for k in KEYS}
    states = node.subscribe("state", VehicleState, depth=64)
    airborne = landed = False
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not landed:
        for state in states.drain():
            if state.flying_state in ("takingoff", "hovering", "flying"):
                airborne = True
            elif state.flying_state == "landed" and airborne:
                landed = True
        time.sleep(0.05)
    time.sleep(1.0)  # what was already on its way
    return {"landed": landed, "received": {n: s.counters.received for n, s in subs.items()}}


def main(argv: list[str]) -> int:
    mode, timeout_s, services = argv[0], float(argv[1]), argv[2:]
    with client_node(ENDPOINT, f"compose-{mode}", "bebop1") as node:
        try:
            wait_alive(node, services, timeout_s=60.0)
        except RuntimeError as exc:
            print(json.dumps({"error": str(exc)}), flush=True)
            return 1
        print("READY", flush=True)
        start = time.monotonic()
        result = observe(node, timeout_s) if mode == "observe" else spy(node, timeout_s)
        result["watched_s"] = round(time.monotonic() - start, 2)
        print(json.dumps(result, sort_keys=True), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
