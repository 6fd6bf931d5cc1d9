"""A graceful stop for a run a person drives: the first SIGINT or SIGTERM asks training to stop at the next point where
everything is stored (after the current env step has gone into the buffers), with a final checkpoint; a second one
exits at once.

The launcher installs the handlers (:func:`install`); the metrics and checkpoint callbacks stop at the next rollout end
(:func:`stop_if_requested`); the launcher then says what was saved and exits with 128 + the signal's number.
"""

import os
import signal
import sys
from types import FrameType

#: The signals that ask for a stop: Ctrl-C, and what ``docker stop``, systemd and cluster schedulers send.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)

_requested: int | None = None
_saved: tuple[str, int] | None = None
_what: str = "stopping after the current step with a checkpoint"


class StopTraining(KeyboardInterrupt):
    """Raised by a callback once the run is stored: rl_zoo3 (and any caller of ``learn``) treats it as Ctrl-C."""


def _handler(signum: int, frame: FrameType | None) -> None:
    global _requested
    if _requested is not None:
        os._exit(128 + signum)  # the second signal: at once, as a person pressing Ctrl-C twice means
    _requested = signum
    print(
        f"sb3-silri: {signal.Signals(signum).name}: {_what} (send it again to exit at once, without saving)",
        file=sys.stderr,
        flush=True,
    )


def install(what: str = "stopping after the current step with a checkpoint") -> None:
    """
    Handle SIGINT and SIGTERM as stop requests in this process (call in the main thread).

    :param what: What the process does on a request, as the line printed then says it
    """
    global _what
    reset()
    _what = what
    restore()


def restore() -> None:
    """
    Put the handlers back, keeping any request already made: for after a library replaced them (``ray.init``
    installs its own SIGTERM handler, which exits without a checkpoint). Call in the main thread.
    """
    for stop_signal in STOP_SIGNALS:
        signal.signal(stop_signal, _handler)


def reset() -> None:
    """Forget any request and saved checkpoint (a new run in the same process)."""
    global _requested, _saved
    _requested, _saved = None, None


def requested() -> int | None:
    """:return: The number of the signal that asked for a stop, or None"""
    return _requested


def note_saved(folder: str, num_timesteps: int) -> None:
    """:param folder: The checkpoint written for the stop :param num_timesteps: The env steps it holds"""
    global _saved
    _saved = (folder, num_timesteps)


def saved() -> tuple[str, int] | None:
    """:return: The checkpoint written for the stop and its env steps, or None"""
    return _saved


def stop_if_requested() -> None:
    """:raises StopTraining: If a stop was requested"""
    if _requested is not None:
        raise StopTraining(f"stopped by {signal.Signals(_requested).name}")
