"""The ``hsr-curate`` command: a Typer app whose verbs plug themselves in.

Each module in :mod:`hsr_curate.verbs` defines ``register(app)``; this file only discovers them, so
a stage adds its verb without touching the others. No logic lives here: verbs call pure stage
functions. Errors: an :class:`~hsr_curate.errors.HsrError` becomes one ``error: ...`` line and exit
code 2; a usage error click's message and exit 2; any other exception one line and exit 1, with
the traceback only under ``--debug``. Ctrl-C exits 130 (see :func:`main`).
"""

from __future__ import annotations

import contextlib
import importlib
import os
import pkgutil
import signal
import sys
import threading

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

_state = {"debug": False, "interrupted": False}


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


def _quiet_library_logs() -> None:
    """Libraries (``datasets``, ``lerobot``) log an ``ERROR:...`` line for failures we report
    ourselves as one ``error:`` line; keep their logs at CRITICAL unless ``--debug``."""
    import logging

    os.environ.setdefault("DATASETS_VERBOSITY", "critical")  # datasets sets its level on import
    for name in ("datasets", "lerobot", "huggingface_hub", "fsspec"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


def _on_sigint(signum, frame) -> None:  # noqa: ANN001 - signal handler signature
    _state["interrupted"] = True
    signal.default_int_handler(signum, frame)


def _interrupted(hard: bool) -> None:
    """One line, exit 130. ``hard`` (the console script) skips interpreter teardown, where library
    threads (lerobot's image writers, pyarrow) may still hold locks or already be frozen."""
    from hsr_curate.fsutil import interrupt_note

    with contextlib.suppress(Exception):
        sys.stdout.flush()
    sys.stderr.write(f"interrupted; {interrupt_note()}\n")
    sys.stderr.flush()
    if hard:
        os._exit(130)
    sys.exit(130)


def _holding_out(args: list[str]):
    """The ``--out`` lock for the whole command, not just its final rename: a second run into
    the same ``--out`` (a training run's checkpoints, a bench's caches) is refused at its start."""
    from hsr_curate.fsutil import output_lock

    out = None
    for i, a in enumerate(args):
        if a == "--out" and i + 1 < len(args):
            out = args[i + 1]
        elif a.startswith("--out="):
            out = a.split("=", 1)[1]
    if out is None or "--help" in args:
        return contextlib.nullcontext()
    return output_lock(out)


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point.

    Exit codes: 0 success, 2 an :class:`HsrError` (bad input; also under ``--debug``, which adds the
    traceback), 1 an internal error, 130 an interrupt (Ctrl-C / SIGINT: never a success; one line
    saying whether anything was written). Typer turns KeyboardInterrupt into a *returned* 130 in
    non-standalone mode, so the handler records the interrupt and the return code is honoured.
    """
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    os.environ.setdefault("SVT_LOG", "1")
    args = sys.argv[1:] if argv is None else argv
    debug = "--debug" in args or os.environ.get("HSR_CURATE_DEBUG") == "1"
    _state["interrupted"] = False
    from hsr_curate.fsutil import reset_run_record

    reset_run_record()
    if not debug:
        _quiet_library_logs()
    previous = None
    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGINT) not in (
        signal.SIG_IGN,
        None,
    ):
        previous = signal.signal(signal.SIGINT, _on_sigint)
    try:
        with _holding_out(args):
            rc = app(args=args, standalone_mode=False)
    except HsrError as e:
        if debug:
            import traceback

            traceback.print_exc()
        sys.stderr.write(f"error: {e}\n")
        sys.exit(e.exit_code)
    except typer.Exit as e:
        rc = e.exit_code
    except (typer.Abort, KeyboardInterrupt):
        _state["interrupted"] = True
        rc = 130
    except Exception as e:  # noqa: BLE001 - the last line of defence for users
        if isinstance(e, typer.TyperException) and hasattr(e, "show"):  # usage errors (typer's click)
            e.show()
            sys.exit(getattr(e, "exit_code", 2))
        if debug:
            raise
        sys.stderr.write(f"error: {e.__class__.__name__}: {e} (rerun with --debug for the traceback)\n")
        sys.exit(1)
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    if _state["interrupted"] or rc == 130:  # typer returns 130 for a KeyboardInterrupt
        _interrupted(hard=argv is None)  # in-process callers (tests' invoke) get SystemExit
    if isinstance(rc, int) and rc != 0:
        sys.exit(rc)
