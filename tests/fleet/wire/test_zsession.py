"""The shared Zenoh flags become one configuration: --lease among them."""

from __future__ import annotations

import argparse
import json

import pytest

from fleet.wire.zsession import add_zenoh_args, config_from_args, zenoh_config


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="x")
    add_zenoh_args(p)
    return p


def test_the_lease_flag_sets_the_link_lease_in_milliseconds() -> None:
    config = config_from_args(_parser().parse_args(["--lease", "0.5"]))
    assert json.loads(config.get_json("transport/link/tx/lease")) == 500


def test_without_the_flag_zenohs_default_lease_stays() -> None:
    default = json.loads(zenoh_config().get_json("transport/link/tx/lease"))
    config = config_from_args(_parser().parse_args([]))
    assert json.loads(config.get_json("transport/link/tx/lease")) == default == 10000


@pytest.mark.parametrize("value", ["0", "-1", "0.05", "abc", "nan", "1e9"])
def test_a_lease_out_of_range_is_a_usage_error(
    value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as info:
        _parser().parse_args(["--lease", value])
    assert info.value.code == 2
    assert "--lease" in capsys.readouterr().err
