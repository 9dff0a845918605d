"""The one way a resource of this project closes at the end of a ``with`` block."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from typing_extensions import Self  # typing.Self from Python 3.11


class Closing:
    """A resource with a ``close()`` that a ``with`` block calls on the way out, however it
    leaves: ``__enter__`` gives the resource itself, ``__exit__`` closes it and lets an
    exception through. A subclass defines ``close``, which must be safe to call twice."""

    def close(self) -> None:
        raise NotImplementedError(f"{type(self).__name__} must define close()")

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
