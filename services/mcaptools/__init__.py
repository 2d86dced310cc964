"""MCAP recording tools: the run writer, Foxglove viewing messages, recovery,
inspection and reports.

A run file holds two kinds of channels:

* one **raw** channel per Zenoh key expression (topic = the key expression,
  message encoding ``msgpack``, the exact payload bytes as received, schema
  ``jsonschema`` from ``schemas.jsonschema_for``) - the record replay and
  every check are built on;
* **viewing** channels under ``view/<vehicle>/...`` in JSON with the Foxglove
  JSON schemas (camera as ``foxglove.CompressedImage``, detections and tracks
  as ``foxglove.ImageAnnotations``, plot series as plain JSON), because
  Foxglove does not decode msgpack. They are derived and may drop under load;
  the raw channels never do.
"""
