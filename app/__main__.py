"""``python -m app``: the ``roadahead`` command line."""

from app.cli import app

app(prog_name="roadahead")
