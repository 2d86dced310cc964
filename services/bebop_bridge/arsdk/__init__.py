"""Our own small ARSDK3 implementation for the Parrot Bebop 2.

* ``frames``: ARNetworkAL frames (the 7-byte header, acks, buffer ids).
* ``commands``: the command/event table with ids from Parrot's arsdk-xml, the
  argument codec and the typed events.
* ``discovery``: the JSON handshake over TCP (controller and drone side), and where a
  real Bebop 2 is.
* ``client``: ``BebopClient``, the backend-facing controller.

Both sides (the client and ``services.fake_bebop``) use these modules, so the
protocol is written once.
"""
