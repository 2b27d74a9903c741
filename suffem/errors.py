"""The errors suffem raises for what a user can cause, each with its exit code (README).

Every one of them is raised on every rank alike (the checks that need local data agree first,
see :mod:`suffem.lifecycle`), so that a run under mpirun ends on all ranks with one message.
"""


class SuffemInputError(ValueError):
    """Bad user input: the message names the field and what is allowed. Exit code 2."""

    exit_code = 2


class SuffemComputationError(RuntimeError):
    """A computation that cannot go on: a time step or a solver failed. Exit code 3.

    The run's record up to the last accepted step is kept; the message says what to change.
    Raised on every rank alike: the decisions behind it are taken on reduced values."""

    exit_code = 3
    collective = True


class SolverFailure(SuffemComputationError):
    """A linear or nonlinear solve did not converge (its PETSc reason in the message)."""


def require(condition: bool, field: str, allowed: str, got=None) -> None:
    """Raise :class:`SuffemInputError` for ``field`` unless ``condition`` holds."""
    if not condition:
        got_text = "" if got is None else f" (got {got!r})"
        raise SuffemInputError(f"{field}: must be {allowed}{got_text}")
