"""Alembic's migrations, shipped in the wheel as a package so that an installed RoadAhead migrates.

``app.migrate`` finds this folder with :mod:`importlib.resources` and configures Alembic from code
(no ``alembic.ini`` at run time). ``versions/`` is no package: Alembic reads its files by path.
"""
