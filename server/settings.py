"""One typed settings object, built at start-up (never at import) and passed down."""

from __future__ import annotations

import os
from dataclasses import dataclass, fields
from pathlib import Path
from urllib.parse import urlsplit

from core.plant import PlantParams

from records import ticks
from records.db import URL_ENV, Target, parse_url
from records.store import db_path
from studies.plan import DEFAULT_EXPERT_DEMOS, DEFAULT_EXPERT_SEED

ADMIN_TOKEN_ENV = "HSC_ADMIN_TOKEN"
SCHEDULERS = ("shared", "per-session")
TICK_SECONDS = PlantParams.dt  # one session tick


@dataclass(frozen=True)
class Settings:
    """Everything the server can be configured with.

    ``admin_token`` is the experimenter token in clear, only when given (environment
    variable ``HSC_ADMIN_TOKEN`` or argument); otherwise the app generates one on first start,
    prints it once and stores only its hash.
    """

    data_dir: Path = Path("data")
    # The store: None is the data folder's SQLite file; else a URL (records.db: sqlite:///path or
    # postgresql://...), also from HSC_DATABASE_URL. A PostgreSQL store is shared by every
    # worker of every machine; the data folder then holds no data and is not locked.
    database_url: str | None = None
    workers: int = 1  # server processes on one port (hsc serve --workers); > 1 needs a shared store
    db_pool_size: int = 10  # PostgreSQL connections a worker's pool may open (records.pool, docs/scaling.md)
    host: str = "127.0.0.1"
    port: int = 8000
    admin_token: str | None = None
    public_url: str | None = None  # base of participant links; default http://host:port
    # The default study (created on first start): the shipped default protocol (studies/paper.toml)
    # with these overrides where given; None: the protocol's own value.
    trials_per_condition: int | None = None
    trial_steps: int | None = None
    countdown: float | None = None
    expert_trials: int | None = None  # the expert phase's trials (protocols that have one)
    expert_demos: int = DEFAULT_EXPERT_DEMOS  # the default study's expert: the shipped fit
    expert_seed: int = DEFAULT_EXPERT_SEED
    # Session loop.
    scheduler: str = "shared"  # one 30 Hz clock for all sessions, or one task per session
    clock_slots: int = 8  # shared clock: phase groups per tick, each stepped as one batch
    stale_after: float = 0.5  # s without input before ticks hold zero input, flagged stale
    rate_limit: float = 200.0  # client messages per second per connection (token bucket)
    rate_burst: int = 100
    max_message_bytes: int = 64 * 1024  # larger frames close the connection (1009)
    send_queue_states: int = 8  # state frames buffered per client before the oldest drop
    # Storage.
    flush_interval: float = 0.25  # s between the writer's commits
    tick_block: int = ticks.BLOCK  # ticks a session gathers into one stored block (4 = 0.13 s at 30 Hz)
    writer_retain_mb: float = 64.0  # ticks and events kept in memory while writes fail (then the oldest drop)
    # Store health (docs/operations.md): no new trial while writes fail or free space is below the floor.
    min_free_mb: float = 200.0  # free space in the data folder below which no new trial starts
    space_check_interval: float = 5.0  # s between free-space checks
    save_retry_seconds: float = 60.0  # how long a session retries saving a trial's end before it gives up
    # Bounded input.
    event_quota_bytes: int = 256 * 1024  # stored events a participant's messages may cause (meta, visibility, errors)
    max_header_bytes: int = 32 * 1024  # request line and headers of one HTTP request (more: 431)
    max_body_bytes: int = 2**20  # body of one HTTP request (more: 413)
    auth_failures_burst: int = 10  # wrong experimenter tokens accepted at once from one address,
    auth_failures_per_s: float = 1.0  # then this many a second (else 429)
    link_burst: int = 40  # requests to a public study link (/s/...) at once from one address,
    link_per_s: float = 2.0  # then this many a second (else 429)
    # Protocol files (GET /api/protocols, studies created from a file); None: the shipped studies/.
    protocols_dir: Path | None = None
    # HTTP.
    cors_origins: tuple[str, ...] = ()  # closed by default
    allowed_origins: tuple[str, ...] = ()  # browser origins (besides the public URL's) for the participant socket
    # viser 3D monitor (docs/monitor.md): its own port and thread; `hsc serve` turns it on.
    monitor: bool = False
    monitor_host: str = "127.0.0.1"  # keep it on loopback; it also needs the experimenter's link
    monitor_link_ttl: float = 600.0  # s a monitor link from GET /api/monitor stays valid

    def __post_init__(self) -> None:
        object.__setattr__(self, "data_dir", Path(self.data_dir))
        if self.protocols_dir is not None:
            object.__setattr__(self, "protocols_dir", Path(self.protocols_dir))
        object.__setattr__(self, "cors_origins", tuple(self.cors_origins))
        object.__setattr__(self, "allowed_origins", tuple(normalize_origin(o) for o in self.allowed_origins))
        target = self.store_target  # a malformed URL is an error now, not at the first query
        if int(self.workers) < 1:
            raise ValueError(f"workers must be a positive integer, found {self.workers}")
        if self.workers > 1 and not target.shared:
            raise ValueError(f"{self.workers} workers need a store they all share: a SQLite file has one server "
                             f"(found {target}); give --database postgresql://user@host/dbname (docs/scaling.md)")
        if self.scheduler not in SCHEDULERS:
            raise ValueError(f"scheduler must be one of {SCHEDULERS}, found {self.scheduler!r}")
        # A kill -9 loses at most one block being filled plus one writer interval of ticks.
        at_risk = self.flush_interval + self.tick_block * TICK_SECONDS
        if self.flush_interval <= 0 or at_risk > 1.0:
            raise ValueError(f"flush_interval + tick_block / 30 Hz must be at most 1 s (what a kill -9 may "
                             f"lose), found {self.flush_interval} s + {self.tick_block} ticks = {at_risk:.2f} s")
        if int(self.db_pool_size) < 2:
            raise ValueError(f"db_pool_size must be at least 2 (the tick writer's connection and one for the rest), "
                             f"found {self.db_pool_size}")
        for name in ("trials_per_condition", "trial_steps", "expert_trials", "expert_demos", "send_queue_states",
                     "rate_burst", "clock_slots", "tick_block"):
            if getattr(self, name) is not None and int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be a positive integer, found {getattr(self, name)}")
        if (self.countdown is not None and self.countdown < 0) or self.stale_after <= 0 or self.rate_limit <= 0:
            raise ValueError("countdown must be >= 0, stale_after and rate_limit > 0")
        for name in ("writer_retain_mb", "space_check_interval", "save_retry_seconds", "event_quota_bytes",
                     "max_header_bytes", "max_body_bytes", "auth_failures_burst", "auth_failures_per_s",
                     "monitor_link_ttl", "link_burst", "link_per_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, found {getattr(self, name)}")
        if self.min_free_mb < 0:
            raise ValueError(f"min_free_mb must be >= 0 (0: no floor), found {self.min_free_mb}")
        if self.admin_token is not None and len(self.admin_token) < 16:
            raise ValueError(f"the experimenter token must have at least 16 characters, "
                             f"found {len(self.admin_token)}; unset {ADMIN_TOKEN_ENV} to generate one")

    @classmethod
    def build(cls, environ: dict | None = None, **overrides) -> Settings:
        """Settings from keyword overrides plus the environment; unknown keys are errors."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"unknown setting(s) {unknown}; known settings: {sorted(known)}")
        env = os.environ if environ is None else environ
        values = {k: v for k, v in overrides.items() if v is not None}
        if "admin_token" not in values and env.get(ADMIN_TOKEN_ENV):
            values["admin_token"] = env[ADMIN_TOKEN_ENV]
        if "database_url" not in values and env.get(URL_ENV):
            values["database_url"] = env[URL_ENV]
        return cls(**values)

    @property
    def base_url(self) -> str:
        return (self.public_url or f"http://{self.host}:{self.port}").rstrip("/")

    @property
    def db_path(self) -> Path:
        return db_path(self.data_dir)

    @property
    def store_target(self) -> Target:
        """The store these settings name: ``database_url``, else the data folder's SQLite file."""
        return parse_url(self.database_url) if self.database_url else Target("sqlite", path=self.db_path)

    @property
    def participant_origins(self) -> frozenset[str]:
        """Browser origins that may open the participant WebSocket: the public URL's (for a
        loopback address also its other loopback names), plus ``allowed_origins``."""
        base = urlsplit(self.base_url)
        port = f":{base.port}" if base.port else ""
        hosts = LOOPBACK_NAMES if base.hostname in LOOPBACK_NAMES else (base.hostname,)
        own = {normalize_origin(f"{base.scheme}://{'[::1]' if h == '::1' else h}{port}") for h in hosts}
        return frozenset(own | set(self.allowed_origins))


LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1")


def normalize_origin(origin: str) -> str:
    """An origin as browsers send it: ``scheme://host[:port]``, lower case, no default port."""
    u = urlsplit(origin.strip())
    if u.scheme not in ("http", "https") or not u.hostname or u.path not in ("", "/") or u.query or u.username:
        raise ValueError(f"an origin is scheme://host[:port] (http or https, no path), found {origin!r}")
    host = f"[{u.hostname}]" if ":" in u.hostname else u.hostname
    default = {"http": 80, "https": 443}[u.scheme]
    return f"{u.scheme}://{host}" + (f":{u.port}" if u.port and u.port != default else "")
