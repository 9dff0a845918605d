"""The schema's Literals are the control's (fleet.control.params, numpy-free): a file can name
exactly the methods and orders the step runs."""

from __future__ import annotations

from typing import get_args

from fleet.config import schema
from fleet.control import params


def test_the_schemas_method_and_order_are_the_controls() -> None:
    assert get_args(schema.Method) == get_args(params.Method)
    assert get_args(schema.Order) == get_args(params.Order)
