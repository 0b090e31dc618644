"""Notices between the workers of a shared store: PostgreSQL ``NOTIFY`` on one channel.

A worker that changes something another worker must act on at once sends a notice
(:meth:`records.pgstore.PgStore.notify`); every worker listening on :data:`CHANNEL` receives it
within milliseconds (``server.notices`` listens). A notice is a hint to act now, never the
record: the store holds the truth (a withdrawn participant's ``withdrawn_at``), so a worker
that was not listening when a notice went out (its connection lost) reads the store again when
it listens anew. A notice is JSON ``{"kind": ..., ...}``, at most :data:`MAX_BYTES`.

Kinds:

- ``end_session`` ``{"participant_id": int, "reason": "withdrawn" | "deleted"}``: close that
  participant's live session (4403), wherever it runs.
"""

from __future__ import annotations

import json

CHANNEL = "hsc_notices"
MAX_BYTES = 7000  # PostgreSQL's limit is 8000 bytes a payload
KINDS = {"end_session": {"participant_id": int, "reason": str}}


def encode(kind: str, **fields) -> str:
    """The payload of a notice (checked: a notice nobody can read is a bug)."""
    expected = KINDS.get(kind)
    if expected is None:
        raise ValueError(f"unknown notice kind {kind!r}; kinds: {sorted(KINDS)}")
    if set(fields) != set(expected) or not all(isinstance(fields[k], t) for k, t in expected.items()):
        raise ValueError(f"a {kind} notice has {', '.join(f'{k} ({t.__name__})' for k, t in expected.items())}, "
                         f"found {fields!r}")
    text = json.dumps({"kind": kind, **fields})
    if len(text.encode()) > MAX_BYTES:
        raise ValueError(f"a notice is at most {MAX_BYTES} bytes, found {len(text.encode())}")
    return text


def decode(payload: str) -> dict | None:
    """A notice's fields with its ``kind``, or None for a payload this version cannot read (a
    newer worker's kind: ignored, not an error)."""
    try:
        msg = json.loads(payload)
    except ValueError:
        return None
    expected = KINDS.get(msg.get("kind")) if isinstance(msg, dict) else None
    if expected is None or not all(isinstance(msg.get(k), t) for k, t in expected.items()):
        return None
    return msg
