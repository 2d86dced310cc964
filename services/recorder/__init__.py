"""The recorder service: everything on ``helipad/<vehicle>/**`` to one MCAP file.

The Zenoh callback only copies the payload bytes into an unbounded queue (it
never blocks Zenoh and never drops); the main loop hands them to
``services.mcaptools.writer.RunWriter``. SIGINT and SIGTERM finish the file
(summary, index, footer); after a SIGKILL, ``helipad mcap recover`` keeps
everything but the chunk in progress.
"""
