"""Replay of recorded runs through the services (``helipad replay``).

* :mod:`~services.replay.recording`: read the raw channels of a run file
  (``services.mcaptools``), refuse what cannot be replayed with a clear reason.
* :mod:`~services.replay.plan`: which recorded messages are sent, in which
  order, and which outputs each send must be answered by (pure, no Zenoh).
* :mod:`~services.replay.compare`: fresh outputs against recorded ones, matched
  by frame seq (pure).
* :mod:`~services.replay.engine`: the Zenoh side: publish the original bytes,
  pace them, wait for the services (``--fast``), collect their outputs.
* :mod:`~services.replay.stack`: start the router and the services for
  ``--with-services``.

Nothing is imported here, so importing the pure parts never loads Zenoh.
"""
