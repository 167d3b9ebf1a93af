"""A database file made before a column existed gets it, with its default, on opening."""

import sqlite3

from sqlmodel import Session

from server.db import SessionRow, make_engine


def test_an_old_database_file_gets_new_columns(tmp_path):
    path = tmp_path / "old.db"
    with sqlite3.connect(path) as c:  # the sessions table as it was before limits_confirmed
        c.execute(
            "CREATE TABLE sessions (id INTEGER PRIMARY KEY, created DATETIME, name VARCHAR,"
            " driver VARCHAR, block INTEGER, setup INTEGER, seed INTEGER, config JSON,"
            " code_version VARCHAR, parent_id INTEGER, seed_pixel JSON, start_state JSON,"
            " target JSON, obstacles JSON, estop BOOLEAN)"
        )
        c.execute(
            "INSERT INTO sessions (id, name, driver, block, setup, seed, config,"
            " code_version, estop) VALUES (1, 'old', 'sim', 2, 1, 0, '{}', '', 0)"
        )
    make_engine(path)
    engine = make_engine(path)  # a second opening adds nothing twice
    with Session(engine) as db:
        assert db.get(SessionRow, 1).limits_confirmed is True
    with sqlite3.connect(path) as c:
        names = [row[1] for row in c.execute("PRAGMA table_info(sessions)")]
    assert names.count("limits_confirmed") == 1
