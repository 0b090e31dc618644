"""Choosing the store: --database / HSC_DATABASE_URL (records/db.py URLs), the default (the data
folder's SQLite file, as before), and --workers N refused without a shared store."""

from __future__ import annotations

from pathlib import Path

import pytest

from records.db import parse_url, redact
from server.cli import main
from server.settings import Settings


def test_urls_name_a_sqlite_file_or_a_postgresql_database():
    assert parse_url("sqlite:////abs/db.sqlite3").path == Path("/abs/db.sqlite3")  # as SQLAlchemy spells them
    assert parse_url("sqlite:///rel/db.sqlite3").path == Path("rel/db.sqlite3")
    assert parse_url("data/hsc.sqlite3").kind == "sqlite" and not parse_url("x.sqlite3").shared
    pg = parse_url("postgresql://hsc:secret@db.example.org:5433/hsc")
    assert pg.kind == "postgresql" and pg.shared and "secret" not in str(pg)
    assert redact("postgres://u:p@h/d") == "postgres://u:***@h/d"
    with pytest.raises(ValueError, match="starts with sqlite:/// or postgresql://"):
        parse_url("mysql://u@h/d")


def test_no_flag_is_the_data_folders_sqlite_file(tmp_path):
    s = Settings.build(environ={}, data_dir=tmp_path)
    assert s.store_target.kind == "sqlite" and s.store_target.path == tmp_path / "hsc.sqlite3"
    env = Settings.build(environ={"HSC_DATABASE_URL": "postgresql://h/d"}, data_dir=tmp_path)
    assert env.store_target.shared and env.store_target.url == "postgresql://h/d"
    given = Settings.build(environ={"HSC_DATABASE_URL": "postgresql://h/d"}, database_url="sqlite:///x.db")
    assert given.store_target.path == Path("x.db")  # the argument wins over the environment


def test_more_than_one_worker_needs_a_shared_store(tmp_path, capsys):
    with pytest.raises(ValueError, match="2 workers need a store they all share"):
        Settings(data_dir=tmp_path, workers=2)
    assert main(["serve", "--workers", "2", "--data", str(tmp_path), "--no-monitor"]) == 2
    err = capsys.readouterr().err
    assert "need a store they all share" in err and "--database postgresql://" in err
    assert not (tmp_path / "hsc.sqlite3").exists()  # refused before anything was created
