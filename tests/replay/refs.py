"""Reference outputs of in-process replay on short runs, and their regeneration.

For each run of :data:`tests.replay.recordings.REFERENCE_RUNS` the run file is made
afresh, replayed in one process, and every output the services publish is kept in
``tests/data/replay/<run>.jsonl``: one line per message, its key and its decoded fields
(bytes as a digest, wall-clock measurements left out). ``test_replay_inprocess`` fails
when the outputs differ from the file; after a deliberate change::

    .venv/bin/python -m tests.replay.refs          # rewrite the files, say what changed
    .venv/bin/python -m tests.replay.refs --check  # only say what changed (exit 1 if any)
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import schemas
from schemas import keys
from services.replay.compare import MEASUREMENTS
from services.replay.inprocess import replay_in_process
from services.replay.recording import OUTPUT_KEYS, load_recording
from tests.replay.recordings import REFERENCE_RUNS, live_run

DATA = Path(__file__).resolve().parents[1] / "data" / "replay"


def digest(name: str, payload: bytes) -> dict[str, Any]:
    """One output as a JSON-able line: key, then fields (bytes as sha256 and length)."""
    msg = schemas.decode(payload, keys.spec_for(name).msg_type)
    out: dict[str, Any] = {"key": name}
    for field, value in vars(msg).items():
        if field in MEASUREMENTS.get(name, ()):
            continue
        if isinstance(value, bytes | bytearray):
            value = f"sha256:{hashlib.sha256(value).hexdigest()[:16]} ({len(value)} bytes)"
        out[field] = value
    return json.loads(json.dumps(out))  # tuples as lists, as read back from the file


def fresh_outputs(run: str) -> list[dict[str, Any]]:
    """Make run ``run``, replay it in one process, its outputs as lines (key order)."""
    with tempfile.TemporaryDirectory(prefix="helipad-refs-") as tmp:
        return outputs_of(live_run(Path(tmp) / f"{run}.mcap", REFERENCE_RUNS[run]))


def outputs_of(path: Path) -> list[dict[str, Any]]:
    """Replay run file ``path`` in one process (default settings), its outputs as lines."""
    services = replay_in_process(load_recording(path), env={})
    outputs: dict[str, list[bytes]] = {}
    for s in services:
        for key, payloads in s.outputs.items():
            outputs.setdefault(key, []).extend(payloads)
    return [digest(key, p) for key in OUTPUT_KEYS for p in outputs.get(key, [])]


def read_reference(run: str) -> list[dict[str, Any]] | None:
    path = DATA / f"{run}.jsonl"
    if not path.exists():
        return None
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def write_reference(run: str, lines: Sequence[Mapping[str, Any]]) -> Path:
    DATA.mkdir(parents=True, exist_ok=True)
    path = DATA / f"{run}.jsonl"
    path.write_text("".join(json.dumps(line, separators=(",", ":")) + "\n" for line in lines))
    return path


def changes(
    old: Sequence[Mapping[str, Any]] | None, new: Sequence[Mapping[str, Any]], n_listed: int = 8
) -> list[str]:
    """What differs, in words: per key the counts, then the first differing messages.

    Messages are paired by key, seq and rank within the seq (a frame can have two tracks).
    """
    if old is None:
        return [f"no reference yet: {len(new)} outputs"]
    a, b = _indexed(old), _indexed(new)
    out: list[str] = []
    listed = 0
    for key in dict.fromkeys([k for k, _, _ in (*a, *b)]):
        ids = sorted({i for i in (*a, *b) if i[0] == key}, key=lambda i: (str(i[1]), i[2]))
        changed = [i for i in ids if a.get(i) != b.get(i)]
        if not changed:
            continue
        n_old, n_new = sum(i in a for i in ids), sum(i in b for i in ids)
        out.append(f"{key}: {n_old} -> {n_new} messages, {len(changed)} differ")
        for i in changed[: max(0, n_listed - listed)]:
            where = f"  seq {i[1]}" + (f" #{i[2] + 1}" if i[2] else "")
            x, y = a.get(i), b.get(i)
            if x is None or y is None:
                out.append(f"{where}: {'new' if x is None else 'gone'}")
            else:
                fields = [f for f in dict.fromkeys([*x, *y]) if x.get(f) != y.get(f)]
                out.append(
                    f"{where}: "
                    + "; ".join(f"{f} {_short(x.get(f))} -> {_short(y.get(f))}" for f in fields)
                )
            listed += 1
    return out


def _indexed(lines: Sequence[Mapping[str, Any]]) -> dict[tuple[str, Any, int], Mapping[str, Any]]:
    out: dict[tuple[str, Any, int], Mapping[str, Any]] = {}
    rank: dict[tuple[str, Any], int] = {}
    for line in lines:
        group = (line["key"], line.get("seq"))
        rank[group] = rank.get(group, -1) + 1
        out[(*group, rank[group])] = line
    return out


def _short(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 48 else text[:45] + "..."


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m tests.replay.refs",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--check", action="store_true", help="only report, write nothing")
    parser.add_argument(
        "runs",
        nargs="*",
        default=list(REFERENCE_RUNS),
        help=f"runs (default all: {', '.join(REFERENCE_RUNS)})",
    )
    args = parser.parse_args(argv)
    differ = False
    for run in args.runs:
        if run not in REFERENCE_RUNS:
            parser.error(f"unknown run {run!r}; known: {', '.join(REFERENCE_RUNS)}")
        new = fresh_outputs(run)
        diff = changes(read_reference(run), new)
        differ = differ or bool(diff)
        print(f"{run}: " + ("unchanged" if not diff else "changed"))
        for line in diff:
            print(f"  {line}")
        if diff and not args.check:
            print(f"  wrote {write_reference(run, new)}")
    return 1 if differ and args.check else 0


if __name__ == "__main__":
    sys.exit(main())
