"""Pure helipad-landing library: detection, tracking, IBVS and the simulator.

Nothing in here knows about Zenoh, msgpack, files or clocks: time comes in as
arguments, images as numpy arrays.
"""

__version__ = "0.1.0"
