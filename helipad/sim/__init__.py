"""The simulator: a Bebop-like drone flown by PCMD over a pad that can move.

* ``dynamics``: PCMD semantics (docs/architecture.md §5.1), tilt -> acceleration with
  drag, first-order lags, take-off / land manoeuvres.
* ``sensors``: altitude and ground speed at their own rates, noise and bias.
* ``world``: drone + wind gusts + moving pad + stabilised nadir camera pose,
  and the ground truth.
* ``scenarios``: ``static``, ``moving``, ``wind``, ``lowlight``,
  ``sonar-noise``, ``full``, ``high`` (8-12 m up); a trial's start state drawn from its seed.
* ``closedloop``: world -> perception -> landing logic -> PCMD -> drone, in
  message time; ``vision``: the real renderer -> detector -> tracker chain.
"""
