"""The store a URL names: :class:`records.store.Store` (SQLite) or :class:`records.pgstore.PgStore`."""

from __future__ import annotations

from pathlib import Path

from .db import POSTGRESQL, Target, parse_url
from .store import Store


def open_store(url: str | Path | Target, pool_size: int | None = None) -> Store:
    """The store a URL names (:func:`records.db.parse_url`): SQLite or PostgreSQL (``pool_size``:
    its connections in this process, default :data:`records.pgstore.POOL_SIZE`)."""
    target = url if isinstance(url, Target) else parse_url(url)
    if target.kind == POSTGRESQL:
        from .pgstore import POOL_SIZE, PgStore  # psycopg is imported only for a PostgreSQL store

        return PgStore(target.url, pool_size=pool_size or POOL_SIZE)
    return Store(target.path)
