"""Where the real drone frames are: ``../shared/datasets/heliport-landing`` of the checkout.

A checkout elsewhere (a clone in a temporary directory, say) falls back to the
canonical shared copy at ``/work/shared``; when neither exists, the first candidate
is returned so that a test's message names where the data was expected.
"""

from __future__ import annotations

from pathlib import Path

_NAME = Path("datasets") / "heliport-landing"
_CANDIDATES = (
    Path(__file__).resolve().parents[2] / "shared" / _NAME,
    Path("/work/shared") / _NAME,
)

HELIPORT_LANDING = next((p for p in _CANDIDATES if (p / "labels.csv").exists()), _CANDIDATES[0])
