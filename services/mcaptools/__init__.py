"""MCAP recording tools: the run writer, Foxglove viewing messages, recovery,
inspection and reports.

A run file holds two kinds of channels:

* one **raw** channel per Zenoh key expression (topic = the key expression,
  message encoding ``msgpack``, the exact payload bytes as received, schema
  ``jsonschema`` from ``schemas.jsonschema_for``) - the record replay and
  every check are built on;
* **viewing** channels under ``view/<vehicle>/...`` in protobuf with the
  Foxglove schemas (camera as ``foxglove.CompressedImage``, detections and
  tracks as ``foxglove.ImageAnnotations``, plot series as
  ``foxglove.JointStates``, the simulated pose as ``foxglove.FrameTransform``,
  phase and state as ``foxglove.Log``; recordings made before carry them as
  JSON, and the readers take both), because Foxglove does not decode msgpack.
  They are derived and may drop under load; the raw channels never do.
  ``config/foxglove-layout.json`` lays them out.
"""
