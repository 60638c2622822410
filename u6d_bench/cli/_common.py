"""Shared CLI plumbing: turn U6DError into a one-line message and an exit code."""

from __future__ import annotations

import functools
import sys
import warnings

import click

from u6d_bench.errors import U6DError, U6DWarning


def friendly_errors(fn):
    """Decorator for click commands: U6DError -> 'error: ...' on stderr, exit 2.

    Warnings of type U6DWarning are printed as 'warning: ...' lines, not Python warnings.
    """

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        def show(message, category, filename, lineno, file=None, line=None):
            if issubclass(category, U6DWarning):
                click.echo(f"warning: {message}", err=True)
            else:
                sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))

        old = warnings.showwarning
        warnings.showwarning = show
        try:
            return fn(*args, **kwargs)
        except U6DError as e:
            click.echo(f"error: {e}", err=True)
            sys.exit(2)
        except KeyboardInterrupt:
            click.echo("interrupted", err=True)
            sys.exit(130)
        finally:
            warnings.showwarning = old

    return wrapper


def version_option(prog: str):
    """``--version`` for a command: the installed distribution's version (the one source,
    pyproject.toml's ``version``, read by :data:`u6d_bench.__version__`)."""
    from u6d_bench import __version__

    return click.version_option(__version__, "--version", prog_name=prog)
