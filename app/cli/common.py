"""What the estimator's and the service's commands share: the user error, its guard, the output helpers."""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import typer

__all__ = ["CliError", "clean", "dump_json", "guard", "needs_simulator", "one_line", "warn"]


class CliError(Exception):
    """A user error: reported as one line on stderr, exit code 2."""


def warn(msg: str) -> None:
    typer.echo(f"roadahead: warning: {msg}", err=True)


def guard(func: Callable) -> Callable:
    """Turn user errors into one line on stderr and exit code 2 (1 for internal errors)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except CliError as exc:
            typer.echo(f"roadahead: error: {one_line(str(exc))}", err=True)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            typer.echo("roadahead: interrupted", err=True)
            raise typer.Exit(130) from None
        except typer.Exit:
            raise
        except Exception as exc:  # a bug, not the user's fault: still no traceback unless asked
            if os.environ.get("ROADAHEAD_DEBUG"):
                raise
            typer.echo(f"roadahead: internal error: {type(exc).__name__}: {one_line(str(exc))} "
                       "(set ROADAHEAD_DEBUG=1 for the traceback)", err=True)
            raise typer.Exit(1) from None

    return wrapper


@contextmanager
def needs_simulator(command: str) -> Iterator[None]:
    """Around the imports of the simulator (``roadahead_sim``): without its optional extra ``[sim]`` (numba,
    imported by ``roadahead_sim.dynamics`` only) a :class:`CliError` that names the extra, not a traceback."""
    try:
        yield
    except ImportError as exc:
        if exc.name != "numba":
            raise
        cause = exc.__cause__ or exc
        raise CliError(f"{command} needs the simulator's optional extra [sim]: pip install 'roadahead[sim]' "
                       f"(numba: {cause})") from None


def one_line(text: str) -> str:
    return " ".join(text.split())


def clean(obj: Any) -> Any:
    """JSON-safe copy: numpy types to Python, non-finite floats to None."""
    if isinstance(obj, dict):
        return {str(k): clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return clean(obj.tolist())
    if isinstance(obj, np.generic):
        return clean(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def dump_json(obj: Any) -> None:
    """``obj`` as indented JSON on stdout: numpy values as numbers, non-finite floats as null (as :func:`clean`).

    orjson: it encodes numpy arrays and scalars itself, so the result of a long drive is not walked
    twice in Python (once by ``clean``, once by ``json``).
    """
    import orjson

    text = orjson.dumps(obj, option=orjson.OPT_INDENT_2 | orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS)
    typer.echo(text.decode())
