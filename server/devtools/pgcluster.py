"""A throwaway PostgreSQL cluster from Debian's ``postgresql`` binaries, for tests and benches.

``Cluster(folder).start()`` (``folder``: one the ``postgres`` user can reach, e.g. under
``/tmp``; ``Cluster.temporary()`` makes one) runs initdb and pg_ctl (as the ``postgres`` user when we are root:
PostgreSQL refuses to run as root) on a free loopback port, trust authentication, its socket in
the folder; :meth:`Cluster.database` creates a fresh database and returns its URL;
:meth:`Cluster.stop` stops it (``immediate``); :meth:`Cluster.pause` / :meth:`Cluster.resume` stop
it the way a restart does and start it again (the fault suite). ``durable=False`` (tests) turns fsync off.

    .venv/bin/python -m server.devtools.pgcluster /tmp/pg     # start one by hand; prints its URL
"""

from __future__ import annotations

import glob
import itertools
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from .loopback import free_port

BIN_GLOB = "/usr/lib/postgresql/*/bin"


def bin_dir() -> Path | None:
    """The newest installed server binaries (None: Debian's ``postgresql`` is not installed)."""
    found = sorted(glob.glob(BIN_GLOB), key=lambda p: int(Path(p).parent.name) if Path(p).parent.name.isdigit() else 0)
    found = [p for p in found if (Path(p) / "initdb").exists()]
    return Path(found[-1]) if found else None


class Cluster:
    def __init__(self, folder: Path, port: int | None = None, durable: bool = True, settings: dict | None = None):
        self.folder = Path(folder)
        self.data, self.log = self.folder / "pgdata", self.folder / "pg.log"
        self.port = port or free_port()
        self.durable = durable
        self.settings = settings or {}
        self.bin = bin_dir()
        if self.bin is None:
            raise FileNotFoundError(f"no PostgreSQL server binaries under {BIN_GLOB}; "
                                    "install them with `apt-get install postgresql`")
        self._names = itertools.count(1)
        self._remove = False

    @classmethod
    def temporary(cls, **kw) -> Cluster:
        """A cluster in a new folder under the system's temporary folder (removed by :meth:`stop`)."""
        c = cls(Path(tempfile.mkdtemp(prefix="hsc-pg-")), **kw)
        c._remove = True
        return c

    def _run(self, *args: str, **kw) -> subprocess.CompletedProcess:
        cmd = [str(self.bin / args[0]), *args[1:]]
        if os.geteuid() == 0:
            cmd = ["runuser", "-u", "postgres", "--", *cmd]
        done = subprocess.run(cmd, capture_output=True, text=True, **kw)
        if done.returncode:
            raise RuntimeError(f"{' '.join(cmd)} failed ({done.returncode}): {done.stderr.strip() or done.stdout.strip()}")
        return done

    def start(self) -> Cluster:
        self.folder.mkdir(parents=True, exist_ok=True)
        if os.geteuid() == 0:
            shutil.chown(self.folder, "postgres", "postgres")
        self._run("initdb", "-D", str(self.data), "-A", "trust", "-U", "postgres", "-E", "UTF8")
        opts = {"listen_addresses": "127.0.0.1", "unix_socket_directories": str(self.folder),
                "max_connections": "300", **({} if self.durable else {"fsync": "off", "full_page_writes": "off",
                                                                      "synchronous_commit": "off"}),
                **self.settings}
        self._opts = " ".join(f"-c {k}={v}" for k, v in opts.items()) + f" -p {self.port}"
        self._run("pg_ctl", "-D", str(self.data), "-l", str(self.log), "-w", "-t", "60", "-o", self._opts, "start")
        return self

    def pause(self) -> None:
        """``pg_ctl stop -m fast``: what a managed database's restart or failover does (every
        backend is told AdminShutdown, every connection closes); :meth:`resume` starts it again."""
        self._run("pg_ctl", "-D", str(self.data), "-m", "fast", "-w", "-t", "60", "stop")

    def resume(self) -> None:
        """Start the cluster stopped by :meth:`pause` (same port, same data)."""
        self._run("pg_ctl", "-D", str(self.data), "-l", str(self.log), "-w", "-t", "60", "-o", self._opts, "start")

    def url(self, dbname: str = "postgres") -> str:
        return f"postgresql://postgres@127.0.0.1:{self.port}/{dbname}"

    def database(self, name: str | None = None) -> str:
        """A new empty database; its URL."""
        import psycopg

        name = name or f"t{os.getpid()}_{next(self._names)}"
        with psycopg.connect(self.url(), autocommit=True) as c:
            c.execute(f'CREATE DATABASE "{name}" TEMPLATE template0 STRATEGY FILE_COPY')
        return self.url(name)

    def drop(self, url: str) -> None:
        import psycopg

        name = url.rsplit("/", 1)[1]
        with psycopg.connect(self.url(), autocommit=True) as c:
            c.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')

    def stop(self) -> None:
        try:
            self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "-w", "stop")
        except RuntimeError:
            pass
        if self._remove:
            shutil.rmtree(self.folder, ignore_errors=True)


if __name__ == "__main__":
    c = (Cluster(Path(sys.argv[1])) if len(sys.argv) > 1 else Cluster.temporary()).start()
    print(c.database("hsc"))
