"""fleet.node.closing: a ``with`` block closes the resource however it leaves."""

from __future__ import annotations

import pytest

from fleet.node.closing import Closing


class _Counted(Closing):
    def __init__(self) -> None:
        self.closed = 0

    def close(self) -> None:
        self.closed += 1


def test_the_block_gives_the_resource_and_closes_it_once() -> None:
    with _Counted() as resource:
        assert resource.closed == 0
    assert resource.closed == 1


def test_an_exception_leaves_the_block_closed_and_goes_on() -> None:
    resource = _Counted()
    with pytest.raises(KeyError), resource:
        raise KeyError("x")
    assert resource.closed == 1


def test_a_resource_without_close_says_which_class() -> None:
    with (
        pytest.raises(NotImplementedError, match="Bare must define close"),
        type("Bare", (Closing,), {})(),
    ):
        pass
