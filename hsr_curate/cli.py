"""The ``hsr-curate`` command: a Typer app whose verbs plug themselves in.

Each module in :mod:`hsr_curate.verbs` defines ``register(app)``; this file only discovers them, so
a stage adds its verb without touching the others. No logic lives here: verbs call pure stage
functions. Errors: an :class:`~hsr_curate.errors.HsrError` becomes one ``error: ...`` line and exit
code 2; any other exception one line and exit 1, with the traceback only under ``--debug``.
"""

from __future__ import annotations

import importlib
import os
import pkgutil
import sys

import typer

from hsr_curate import __version__
from hsr_curate.errors import HsrError

app = typer.Typer(
    name="hsr-curate",
    help="Curate the slice of a robot-learning prior that helps a new task (Hierarchical Skill Retrieval).",
    rich_markup_mode="rich",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)

_state = {"debug": False}


def _version(value: bool) -> None:
    if value:
        typer.echo(f"hsr-curate {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version."
    ),
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks on errors."),
) -> None:
    _state["debug"] = debug or os.environ.get("HSR_CURATE_DEBUG") == "1"


def _register_verbs() -> None:
    from hsr_curate import verbs

    for mod in sorted(pkgutil.iter_modules(verbs.__path__), key=lambda m: m.name):
        if mod.name.startswith("_"):
            continue
        module = importlib.import_module(f"{verbs.__name__}.{mod.name}")
        module.register(app)


_register_verbs()


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point."""
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    os.environ.setdefault("SVT_LOG", "1")
    args = sys.argv[1:] if argv is None else argv
    debug = "--debug" in args or os.environ.get("HSR_CURATE_DEBUG") == "1"
    try:
        app(args=args, standalone_mode=False)
    except HsrError as e:
        if debug:
            raise
        sys.stderr.write(f"error: {e}\n")
        sys.exit(e.exit_code)
    except typer.Exit as e:
        sys.exit(e.exit_code)
    except typer.Abort:
        sys.stderr.write("aborted\n")
        sys.exit(130)
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        sys.exit(130)
    except Exception as e:  # noqa: BLE001 - the last line of defence for users
        import click

        if isinstance(e, click.ClickException):
            e.show()
            sys.exit(e.exit_code)
        if debug:
            raise
        sys.stderr.write(f"error: {e.__class__.__name__}: {e} (rerun with --debug for the traceback)\n")
        sys.exit(1)
