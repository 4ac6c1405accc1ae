"""The campaign's errors, by what the command line does with them (exit 2, or one line and exit 1)."""
from __future__ import annotations


class CampaignError(ValueError):
    """A campaign spec or option that cannot be used (the CLI exits 2)."""

    input_error = True


class CampaignStopped(RuntimeError):
    """The campaign cannot go on (a full disk, a lost Dask scheduler, another campaign on the folder): the CLI
    prints it on one line and exits 1. The lines already in runs.jsonl stay whole, and the same command goes
    on from them."""

    run_failure = True


class ExecutorLost(CampaignStopped):
    """The executor itself failed (the Dask scheduler went away, a task lost worker after worker)."""


class ChunkStopped(Exception):
    """Raised in a worker when a run could not write its folder (a full disk under --keep-runs): carries the
    chunk's lines finished before it, so the parent stores them and stops. Not a failed run: that run is
    missing, and the next invocation flies it again."""

    def __init__(self, lines: list, message: str):
        super().__init__(lines, message)  # both in args: the exception crosses the process boundary by pickle
        self.lines, self.message = lines, message

    def __str__(self) -> str:
        return self.message
