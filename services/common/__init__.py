"""The Zenoh glue shared by every service (outside the pure ``helipad`` library).

* :mod:`~services.common.zenoh_config`: ``zenoh.Config`` from the standard flags
  (``--mode``, ``--connect``, ``--listen``, ``--config``, ``--no-multicast-scouting``)
  and ``ZENOH_CONFIG``.
* :mod:`~services.common.settings`: a frozen dataclass per service, filled from
  defaults < settings file < ``HELIPAD_*`` environment < flags.
* :mod:`~services.common.node`: the ``Node`` API service logic is written against
  (typed publish/subscribe through the codec, latest-value and bounded FIFO
  receive with timeout, per-key counters, liveliness watches).
* :mod:`~services.common.runner`: ``run_service`` and ``ZenohNode``, the real
  transport: one session, signals, status log, guaranteed ``session.close()``.
* :mod:`~services.common.testing`: ``FakeNode``, the in-memory scripted double.
* :mod:`~services.common.procs`: start a local router / service processes, stop them.
* :mod:`~services.common.echo`: a small echo service for tests and benchmarks.

Nothing is imported here, so ``import services.common.testing`` never loads Zenoh.
"""
