"""``helipad replay --bus`` through a real router into the real recorder.

A synthetic run's inputs are republished byte-identical and in recorded order. The
replay of a real landing, in one process and through the services as processes
(``--processes``), is tested on the ``helipad up --record`` run of
``test_recorded_up_run.py``: one recorded landing serves both files' tests.
"""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import pytest

from services.common.procs import client_args, start_module, start_router, stop_process
from services.mcaptools.synthetic import SyntheticRun, synthetic_run
from services.mcaptools.writer import RunWriter
from services.replay.recording import INPUT_KEYS, load_recording
from tests.replay.cli import replay_cli

pytestmark = pytest.mark.timeout(180)

REPO = Path(__file__).resolve().parents[2]


def test_inputs_are_republished_byte_identical_in_recorded_order(tmp_path):
    source = tmp_path / "source.mcap"
    with RunWriter(source) as writer:
        for key, payload, log_ns in synthetic_run(SyntheticRun(duration_s=1.5), seed=5):
            writer.write(key, payload, log_ns)
    router, endpoint = start_router()
    recorder = start_module(
        "services.recorder",
        # Not niced: it must finish within stop_process's wait on a busy machine.
        [*client_args(endpoint), "-o", str(tmp_path / "heard.mcap"), "--nice", "0"],
        stderr=subprocess.DEVNULL,
    )
    try:
        code, summary, _ = replay_cli(str(source), "--bus", "--speed", "5", *client_args(endpoint))
        time.sleep(0.3)  # the last samples reach the recorder
    finally:
        stop_process(recorder)
        stop_process(router)
    assert code == 0 and not summary["no_subscriber"]
    sent = [m for m in load_recording(source).messages if m.name in INPUT_KEYS]
    heard = load_recording(tmp_path / "heard.mcap").messages
    assert [(m.key_expr, m.payload) for m in heard] == [(m.key_expr, m.payload) for m in sent]
    assert summary["sent"]["camera/image"] == 45
