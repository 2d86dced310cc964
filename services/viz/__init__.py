"""The live view: the recorder's Foxglove viewing channels, served over WebSocket.

``python -m services.viz`` (or ``helipad up --viz``) needs the optional extra
``viz`` (foxglove-sdk). Open Foxglove, "Open connection", ``ws://HOST:8765``.
"""
