"""Optuna storages for :mod:`sb3_hybrid_ddpg.tuning`'s studies: an RDB URL with heartbeats and the retry of a killed
worker's trial, or a journal file; each refused in one line when it cannot hold a study."""

from __future__ import annotations

import importlib.util
import random
import time
import warnings
from pathlib import Path

import optuna
import sqlalchemy
from optuna.storages import JournalStorage, RDBStorage, RetryHeartbeatStaleTrialCallback
from optuna.storages.journal import JournalFileBackend

from .rundir import RunError


def make_storage(url: str, heartbeat_interval: int = 30, grace_period: int = 120) -> optuna.storages.BaseStorage:
    """Any Optuna storage: an RDB URL (``sqlite:///``, ``postgresql://``) with heartbeats and retries of
    the trials of killed workers, or ``journal:<path>`` for Optuna's journal file storage.

    ``postgresql://`` goes to whichever PostgreSQL driver is installed (SQLAlchemy 2.1 maps it to psycopg 3 only).

    :raises ValueError: a URL that names no storage, or a file in a folder that does not exist
    """
    if url.startswith("journal:"):
        path = Path(url[len("journal:") :])
        if not path.name:
            raise ValueError("storage journal: needs a file, e.g. journal:runs/tune.log")
        if not path.parent.is_dir():
            raise ValueError(f"storage {url}: folder {path.parent} does not exist")
        return JournalStorage(JournalFileBackend(str(path)))
    try:
        parsed = sqlalchemy.engine.make_url(url)
    except sqlalchemy.exc.ArgumentError:
        raise ValueError(
            f"storage {url!r} is not a database URL (sqlite:///file.db, postgresql://user:password@host/db) "
            "nor journal:<file>"
        ) from None
    if parsed.drivername.startswith("sqlite") and parsed.database in (None, "", ":memory:"):
        # Its heartbeat thread opens a connection of its own, to another, empty database; and the study is gone
        # at exit, shared with no other worker.
        raise ValueError(
            f"storage {url}: an in-memory database is lost when the command ends; name a file, "
            "e.g. sqlite:///runs/tune.db"
        )
    if parsed.drivername == "sqlite" and parsed.database:
        folder = Path(parsed.database).parent
        if not folder.is_dir():
            raise ValueError(f"storage {url}: folder {folder} does not exist")
    if parsed.drivername == "postgresql" and importlib.util.find_spec("psycopg") is None:
        url = parsed.set(drivername="postgresql+psycopg2").render_as_string(hide_password=False)
    for attempt in range(5):
        try:
            with warnings.catch_warnings():
                # Heartbeats are marked experimental in Optuna 5; they are what requeues a killed worker's trial.
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                return RDBStorage(
                    url,
                    heartbeat_interval=heartbeat_interval,
                    grace_period=grace_period,
                    heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=2),
                )
        except ImportError as error:  # no driver for the URL's database
            raise RunError(f"storage {parsed.render_as_string()}: {error}") from None
        except sqlalchemy.exc.SQLAlchemyError as error:
            # Workers started together on a new database race to create its schema: the loser retries.
            if attempt == 4:
                raise RunError(f"storage {parsed.render_as_string()}: {getattr(error, 'orig', error)}") from None
            time.sleep(0.5 + random.random())
    raise AssertionError("unreachable")
