"""Exceptions raised by windgraph.

Every error that bad input can cause is a subclass of :class:`WindgraphError`, itself a
:class:`ValueError`, so ``except ValueError`` catches all of them. The message always names
the offending field (a scenario key such as ``grid.radius`` or a function argument) and
what was expected.
"""

from __future__ import annotations


class WindgraphError(ValueError):
    """Base class of every windgraph input or planning error."""


class ScenarioError(WindgraphError):
    """A scenario (file or mapping) is malformed; the message starts with the key path."""

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        super().__init__(f"{key}: {message}" if key else message)


class OutsideDomainError(WindgraphError):
    """A position lies outside the task area, so it has no nearest node."""


class MemoryLimitError(WindgraphError):
    """A computation would allocate more memory than the limit the caller allowed."""


class AssignmentError(WindgraphError):
    """No target assignment serves every UAV (unreachable pairs, too few targets...)."""

    def __init__(self, message: str, unserved: tuple[int, ...] = ()) -> None:
        self.unserved = unserved
        super().__init__(message)


class RoadmapMismatchError(WindgraphError):
    """A saved roadmap does not belong to the scenario it is used with."""
