"""Replay of recorded runs through the services (``helipad replay``).

* :mod:`~services.replay.recording`: index the raw channels of a run file and read
  their payloads as they are delivered (:mod:`~services.replay.mcapstream`, one message
  in memory at a time), refuse what cannot be replayed with a clear reason; which
  services are replayed and their input and output keys, from ``schemas.io``.
* :mod:`~services.replay.consumed`: what each live service consumed, in order, read
  from the outputs it recorded (pure).
* :mod:`~services.replay.inprocess`: the default: each service's class fed that,
  lock-step, in this process.
* :mod:`~services.replay.compare`: fresh outputs against recorded ones, matched by
  frame seq (pure).
* :mod:`~services.replay.run`: one replay from file to summary, in any mode.
* Over Zenoh (``--processes``, ``--bus``): :mod:`~services.replay.plan` (what is
  published and awaited, pure), :mod:`~services.replay.engine` (publish, pace,
  collect), :mod:`~services.replay.stack` (start the router and the services),
  :mod:`~services.replay.bus` (the two tied together).

Nothing is imported here, so importing the pure parts never loads Zenoh.
"""
