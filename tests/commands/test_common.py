"""The CLI's shared pieces (vprtool.commands.common): flags over --set over the config file."""

from __future__ import annotations

import inspect
from typing import Annotated

import typer
from typer.testing import CliRunner

from vprtool.commands.common import Shared, fmt_time, load_cfg, role_flags, shared_options


def test_flags_win_over_set_and_none_means_not_given() -> None:
    cfg = load_cfg(
        None,
        ["filter.particles=500", "topics.scan=/from_set"],
        7,
        **role_flags("/from_flag", None, None, "base_footprint"),
    )
    assert cfg.filter.particles == 500 and cfg.seed == 7
    assert cfg.topics.scan == "/from_flag" and cfg.frames.base == "base_footprint"
    default = load_cfg(None, None)
    assert cfg.topics.odom == default.topics.odom  # an odometry flag not given keeps the config's


def test_fmt_time_is_utc_with_milliseconds() -> None:
    assert fmt_time(1_700_000_000_123_456_789) == "2023-11-14T22:13:20.123+00:00"


def test_shared_options_append_the_flags_and_hand_them_over_as_one_object() -> None:
    seen: list[Shared] = []

    @shared_options("base_frame", "seed", "sets")
    def cmd(name: Annotated[str, typer.Argument()], *, shared: Shared) -> None:
        seen.append(shared)

    assert list(inspect.signature(cmd).parameters) == ["name", "base_frame", "seed", "sets"]
    app = typer.Typer()
    app.command()(cmd)
    app.command("other")(lambda: None)  # two commands: typer keeps the command name
    r = CliRunner().invoke(app, ["cmd", "x", "--seed", "4", "--set", "a.b=1", "--set", "c.d=2"])
    assert r.exit_code == 0, r.output
    assert seen == [Shared(base_frame=None, seed=4, sets=["a.b=1", "c.d=2"])]
    assert seen[0].cfg  # the config comes from the same object
