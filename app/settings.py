"""Service settings: one pydantic-settings class, environment prefix ``ROADAHEAD_``.

``ADMIN_TOKEN`` has no default: admin calls are refused until it is set, and a
placeholder value is refused outright (the full-stack-fastapi-template rule).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Literal

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

_PLACEHOLDERS = {"changeme", "change-me", "secret", "admin", "password", "token"}


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="ROADAHEAD_", extra="ignore")

    database_url: str = "sqlite:///./roadahead.db"
    broker_url: str | None = None  # unset: the embedded worker; set: Celery on this broker
    admin_token: SecretStr | None = None
    max_body_bytes: int = Field(32 * 1024 * 1024, gt=0)  # also the cap on an inflated gzip body
    max_small_body_bytes: int = Field(1024 * 1024, gt=0)  # every body but a batch's (app/guard.py)
    worker_threads: int = Field(2, ge=1, le=64)  # batches worked on at once (embedded: that many threads/processes)
    # embedded: each batch processed in a child process of the API's ("process", app/worker/processes.py), so the
    # processing does not hold the API's GIL; "thread": in a thread of the API process (lighter: no child processes)
    embedded_worker: Literal["process", "thread"] = "process"
    chunk_wait_s: float = Field(600.0, ge=0)  # how long a chunk waits for its missing predecessor
    sweep_interval_s: float = Field(5.0, gt=0)
    # a received batch is worked on this long after it arrives, so a backlog's chunks come as one run
    dispatch_delay_s: float = Field(0.25, ge=0, le=60)
    stuck_after_s: float = Field(300.0, gt=0)  # a batch 'processing' this long is taken as orphaned
    # transient failures (a timeout, a lost connection, a worker lost): retried with exponential backoff
    max_attempts: int = Field(8, ge=1, le=100)  # attempts before a batch failing transiently ends failed
    retry_base_s: float = Field(5.0, gt=0)  # the first retry's mean delay; doubled each attempt
    retry_max_s: float = Field(600.0, gt=0)  # the longest retry delay
    recency_tau_days: float = Field(180.0, gt=0)  # pooling weight e-folding time
    # a new batch's start_time: at most this far ahead of the server's clock (clock skew) ...
    max_clock_ahead_s: float = Field(300.0, ge=0)
    # ... and at most this old (a fleet uploading a backlog); older or later gets 422
    max_batch_age_days: float = Field(365.0, gt=0)
    h3_resolution: int = Field(10, ge=7, le=12)
    # road events (issue 11): detected on the trips processing starts, and their pass spans stored and pooled;
    # off, processing does neither (the events already stored stay and are served); docs/events.md
    events: bool = True
    # a batch's road events are pooled as it is marked done, unless other batches are queued: then with a later
    # batch's, at most this long after (a backlog pooled once, not once a batch); 0: with every batch
    event_pool_delay_s: float = Field(30.0, ge=0, le=3600)
    # a trip none of whose batches is waiting and whose state has not changed this long is closed by the sweep:
    # the events of its last ~80 m decided (app/batches/trip_close.py); 0: never
    trip_close_s: float = Field(1800.0, ge=0)
    worker_name: str | None = Field(None, max_length=100)  # written on the batches a worker claims; default host:pid
    node_modules_dir: str | None = None  # where `npm ci` put the map's Leaflet; unset: node_modules beside app/
    tile_url: str | None = None  # the map's tile layer, e.g. http://127.0.0.1:8080/{z}/{x}/{y}.png; unset: no tiles

    @field_validator("admin_token")
    @classmethod
    def _no_placeholder(cls, v: SecretStr | None) -> SecretStr | None:
        if v is not None:
            raw = v.get_secret_value()
            if raw.strip().lower() in _PLACEHOLDERS or len(raw) < 16:
                raise ValueError("ROADAHEAD_ADMIN_TOKEN must be a real secret of at least 16 characters")
        return v

    @property
    def embedded(self) -> bool:
        return not self.broker_url


@lru_cache
def get_settings() -> Settings:
    return Settings()
