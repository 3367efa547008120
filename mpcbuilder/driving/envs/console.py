"""Logging for the command lines (the demo, the experiment): lines that do not break
progress bars.

:func:`configure_logging` sends log records through ``tqdm.write``, which clears the
bars, prints the line above them and draws them again.
"""

from __future__ import annotations

import logging

LOG_LEVELS = ("debug", "info", "warning", "error")


class _TqdmHandler(logging.Handler):
    def emit(self, record: logging.LogRecord) -> None:
        try:
            from tqdm import tqdm

            tqdm.write(self.format(record))
        except Exception:  # logging must never raise into the caller
            self.handleError(record)


def configure_logging(level: str = "warning") -> None:
    """Log at ``level`` (one of :data:`LOG_LEVELS`) to stderr, above any tqdm bars.

    The third-party HTTP libraries' per-request INFO lines, and JAX's backend probing,
    are kept at WARNING unless ``level`` is ``"debug"``.

    Raises:
      ValueError: for an unknown level.
    """
    name = level.lower()
    if name not in LOG_LEVELS:
        raise ValueError(f"log level must be one of {LOG_LEVELS}, got {level!r}")
    handler = _TqdmHandler()
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    for old in list(root.handlers):
        root.removeHandler(old)
    root.addHandler(handler)
    root.setLevel(name.upper())
    quiet = logging.DEBUG if name == "debug" else logging.WARNING
    # jax says at INFO that it found no TPU: true on every CPU machine, and no news.
    for noisy in ("httpx", "httpcore", "jax._src.xla_bridge"):
        logging.getLogger(noisy).setLevel(quiet)
