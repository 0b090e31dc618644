"""One runtime per data folder; the stored experimenter token is replaced only by `hsc token --reset`."""

from __future__ import annotations

import pytest

from server.cli import main
from server.datalock import DataFolderBusy, DataLock
from server.admin_token import ADMIN_HASH_KEY, TokenMismatch, hash_token
from server.runtime import Runtime
from server.settings import Settings
from records.store import Store

TOKEN, OTHER = "first-token-0123456789", "second-token-0123456789"


def settings(folder, token: str | None = TOKEN) -> Settings:
    return Settings.build(environ={}, data_dir=folder, admin_token=token, expert_demos=3)


def stored_hash(folder) -> str:
    store = Store(folder / "hsc.sqlite3")
    try:
        return store.get_config(ADMIN_HASH_KEY)
    finally:
        store.close()


def test_a_second_runtime_on_a_folder_is_refused_until_the_first_stops(tmp_path):
    with DataLock.acquire(tmp_path, "the first server"):
        with pytest.raises(DataFolderBusy, match=r"in use by the first server \(PID \d+\)"):
            Runtime(settings(tmp_path))
        assert not (tmp_path / "hsc.sqlite3").exists()  # refused before the store was touched
    rt = Runtime(settings(tmp_path))  # free again
    rt.lock.release()
    rt.store.close()


def test_another_token_does_not_replace_the_stored_one(tmp_path, capsys, monkeypatch):
    rt = Runtime(settings(tmp_path))
    rt.store.close()
    rt.lock.release()
    with pytest.raises(TokenMismatch, match="hsc token --reset"):
        Runtime(settings(tmp_path, OTHER))
    assert stored_hash(tmp_path) == hash_token(TOKEN)
    rt = Runtime(settings(tmp_path, None))  # no token given: the stored one stays, nothing printed
    assert rt.generated_token is None and rt.check_admin(TOKEN)
    with pytest.raises(SystemExit):  # --reset is required: nothing happens by accident
        main(["token", "--data", str(tmp_path)])
    monkeypatch.setenv("HSC_ADMIN_TOKEN", OTHER)
    assert main(["token", "--reset", "--data", str(tmp_path)]) == 1  # the runtime holds the folder
    assert "in use" in capsys.readouterr().err
    rt.store.close()
    rt.lock.release()
    assert main(["token", "--reset", "--data", str(tmp_path)]) == 0
    assert stored_hash(tmp_path) == hash_token(OTHER)
    monkeypatch.delenv("HSC_ADMIN_TOKEN")
    capsys.readouterr()
    assert main(["token", "--reset", "--data", str(tmp_path)]) == 0
    new = capsys.readouterr().out.strip().rsplit(" ", 1)[-1]
    assert len(new) >= 16 and stored_hash(tmp_path) == hash_token(new)
    rt = Runtime(settings(tmp_path, new))
    assert rt.check_admin(new) and not rt.check_admin(OTHER)
    rt.store.close()
    rt.lock.release()


def test_token_reset_needs_existing_data(tmp_path, capsys):
    assert main(["token", "--reset", "--data", str(tmp_path / "nothing")]) == 2
    assert "hsc serve" in capsys.readouterr().err
