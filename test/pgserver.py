"""A throw-away PostgreSQL server for tests and benchmarks: a temp dir, 127.0.0.1 and a unix socket
there only, run as the `postgres` user when we are root (initdb refuses root), always removed."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

PG_BIN = Path(os.environ.get("CDAM_PG_BIN", "/usr/lib/postgresql/15/bin"))


def available() -> bool:
    """The binaries, and (as root, where initdb refuses to run) a `postgres` user and runuser."""
    if not ((PG_BIN / "initdb").exists() and (PG_BIN / "pg_ctl").exists()):
        return False
    if os.geteuid() == 0:
        import pwd

        try:
            pwd.getpwnam("postgres")
        except KeyError:
            return False
        return shutil.which("runuser") is not None
    return True


@contextmanager
def postgres_server() -> Iterator[str]:
    """Yields a SQLAlchemy URL of a fresh server; stops and deletes it on exit, whatever happened."""
    d = Path(tempfile.mkdtemp(prefix="cdam-pg-"))
    as_pg: list[str] = []
    if os.geteuid() == 0:
        shutil.chown(d, "postgres")
        as_pg = ["runuser", "-u", "postgres", "--"]
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    db = d / "db"
    started = False
    try:
        subprocess.run(
            [*as_pg, str(PG_BIN / "initdb"), "-D", str(db), "-A", "trust", "-U", "cdam"],
            check=True,
            capture_output=True,
        )
        opts = f"-k {d} -c listen_addresses=127.0.0.1 -p {port}"
        subprocess.run(
            [*as_pg, str(PG_BIN / "pg_ctl"), "-D", str(db), "-o", opts, "-l", str(d / "log"), "-w", "start"],
            check=True,
            capture_output=True,
        )
        started = True
        yield f"postgresql://cdam@127.0.0.1:{port}/postgres"
    finally:
        if started:
            subprocess.run(
                [*as_pg, str(PG_BIN / "pg_ctl"), "-D", str(db), "-m", "fast", "-w", "stop"], capture_output=True
            )
        shutil.rmtree(d, ignore_errors=True)
